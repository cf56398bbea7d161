"""Peak memory of a long run, stage by stage, each in a fresh process: the budget is 1 GB
for 10^7 samples (the pendulum for 1000 s at --sample-dt 1e-4; ``--quick``: 10^6).

    simulate+record   ``simulate pendulum --duration T --sample-dt 1e-4 --out FILE``
    read              ``analyze.load(FILE)``, the whole run as a DataFrame
    summarize         ``analyze summary FILE``
    report            ``analyze report FILE --out DIR``
    replay            ``analyze replay FILE --rrd OUT.rrd``

Each stage runs as the only child of a small launcher that reports
``getrusage(RUSAGE_CHILDREN).ru_maxrss``, the stage's own peak resident set (the launcher's
is not counted, and one stage's peak cannot hide another's).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

BUDGET_MB = 1024.0
DT = 1e-4

LAUNCHER = ("import resource, subprocess, sys\n"
            "subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)\n"
            "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n")  # KiB on Linux

READ = ("import sys, analyze\n"
        "run = analyze.load(sys.argv[1])\n"
        "assert len(run.data) == int(sys.argv[2]) and not run.truncated, len(run.data)\n")


def peak_rss_mb(command: list[str]) -> tuple[float, float]:
    """(peak RSS in MB, wall time in s) of ``command`` run alone in a fresh process."""
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", LAUNCHER, *command], capture_output=True, text=True, check=True)
    return int(result.stdout.split()[-1]) / 1024, time.perf_counter() - started


def stages(samples: int, path: Path) -> dict[str, list[str]]:
    duration = f"{(samples - 1) * DT:.10g}"
    python = sys.executable
    return {
        "simulate+record": [python, "-m", "simulate.cli", "pendulum", "--duration", duration, "--sample-dt", str(DT),
                            "--out", str(path)],
        "read": [python, "-c", READ, str(path), str(samples)],
        "summarize": [python, "-m", "analyze.cli", "summary", str(path)],
        "report": [python, "-m", "analyze.cli", "report", str(path), "--out", str(path.with_name("report"))],
        "replay": [python, "-m", "analyze.cli", "replay", str(path), "--rrd", str(path.with_suffix(".rrd"))],
    }


def run(quick: bool = False) -> list[dict]:
    samples = 1_000_000 if quick else 10_000_000
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for stage, command in stages(samples, Path(folder) / "long.mcap").items():
            peak, seconds = peak_rss_mb(command)
            rows.append({"benchmark": f"peak RSS, {stage}, {samples:.0e} samples", "driftlab": peak,
                         "baseline": BUDGET_MB, "unit": "MB", "ratio": BUDGET_MB / peak,
                         "against": f"the 1 GB budget (stage took {seconds:.0f} s)"})
    return rows


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(f"{row['benchmark']:<40} {row['driftlab']:8.0f} MB  ({row['against']})", flush=True)
