"""Compiled end to end (issue "Compiled end to end"), each figure against its baseline
measured in the same run:

- end to end, every step recorded: ``simulate pendulum --backend cyrk`` for 2000 s at
  rtol 1e-10, atol 1e-12 in a fresh process (imports, kernel cache, recording included),
  against the source translated plainly to scipy (``solve_ivp`` RK45 on the 5x5
  ``np.linalg.solve``, ``benchmarks.source_translation``), also in a fresh process;
- the 10^7-sample run (``--duration 1000 --sample-dt 1e-4``) on each backend: wall time
  against the targets (20 s on cyrk, 60 s on scipy), and its peak RSS against 1 GB (the
  analyze stages on such a file are ``benchmarks.memory``'s);
- ``simulate --help`` against ``python -c "import numpy"`` (target: within 2x);
- time per step of a run (the solve and every step's recorded columns, the file left out)
  against CyRK's own ``nbsolve2_ivp`` on the same compiled right-hand side, the same
  problem and the same first step: its steady cost is the practical floor.

``--quick``: 200 s instead of 2000, 10^6 samples instead of 10^7 (targets scaled).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.memory import peak_rss_mb

ROOT = Path(__file__).resolve().parent.parent
TIGHT = ["--rtol", "1e-10", "--atol", "1e-12"]
MEMORY_BUDGET_MB = 1024.0
TARGET_S_PER_1E7 = {"cyrk": 20.0, "scipy": 60.0}
TRANSLATION = """
import sys, time
import numpy as np
from scipy.integrate import solve_ivp
from benchmarks.source_translation import pendulum_eom
result = solve_ivp(pendulum_eom, (0.0, float(sys.argv[1])), np.array([0.0, 1.0, 1.0, 0.0]), method="RK45",
                   rtol=1e-10, atol=1e-12)
assert result.success
print(result.t.size - 1)
"""


def _wall(command: list[str]) -> tuple[float, str]:
    """Seconds of ``command`` in a fresh process, and its standard output."""
    started = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, check=True, cwd=ROOT)
    return time.perf_counter() - started, done.stdout


def _best_wall(command: list[str], repeat: int) -> float:
    return min(_wall(command)[0] for _ in range(repeat))


def end_to_end(duration: float, folder: Path) -> dict:
    command = [sys.executable, "-m", "simulate.cli", "pendulum", "--backend", "cyrk", "--duration", f"{duration:g}",
               *TIGHT, "--out", str(folder / "every_step.mcap"), "--overwrite"]  # (run twice)
    _wall(command)  # the kernel cache is filled (a first process on a machine compiles)
    driftlab, printed = _wall(command)
    steps = int(printed.split(": ")[1].split()[0])
    baseline, baseline_steps = _wall([sys.executable, "-c", TRANSLATION, f"{duration:g}"])
    return {"benchmark": f"end to end, every step recorded, cyrk, pendulum {duration:g} s", "driftlab": driftlab,
            "baseline": baseline, "unit": "s", "ratio": baseline / driftlab,
            "against": f"the source translated to scipy solve_ivp RK45 + np.linalg.solve ({int(baseline_steps)} steps; "
                       f"driftlab {steps}), fresh processes both (target ratio >= 12.5)"}


def many_samples(samples: int, folder: Path) -> list[dict]:
    rows = []
    duration = f"{(samples - 1) * 1e-4:.10g}"
    for backend, target in TARGET_S_PER_1E7.items():
        command = [sys.executable, "-m", "simulate.cli", "pendulum", "--backend", backend, "--duration", duration,
                   "--sample-dt", "1e-4", "--out", str(folder / f"many_{backend}.mcap")]
        peak, seconds = peak_rss_mb(command)
        scaled = target * samples / 1e7
        rows.append({"benchmark": f"{samples:.0e} samples, {backend}, wall", "driftlab": seconds, "baseline": scaled,
                     "unit": "s", "ratio": scaled / seconds, "against": f"the {scaled:g} s target (fresh process)"})
        rows.append({"benchmark": f"{samples:.0e} samples, {backend}, peak RSS", "driftlab": peak,
                     "baseline": MEMORY_BUDGET_MB, "unit": "MB", "ratio": MEMORY_BUDGET_MB / peak,
                     "against": "the 1 GB budget"})
    return rows


def help_time(repeat: int) -> dict:
    numpy = _best_wall([sys.executable, "-c", "import numpy"], repeat)
    cli = _best_wall([sys.executable, "-m", "simulate.cli", "--help"], repeat)
    return {"benchmark": "simulate --help", "driftlab": cli, "baseline": numpy, "unit": "s", "ratio": numpy / cli,
            "against": f"python -c 'import numpy', best of {repeat} (target ratio >= 0.5)"}


def per_step_against_nbsolve(duration: float, repeat: int) -> dict:
    from CyRK import nbsolve2_ivp

    from simulate.backends.cyrk_backend import compiler
    from simulate.backends.first_step import first_step
    from simulate.kernels.abi import control_block, kernel_args
    from simulate.run import Run, _Prepared, execute

    prepared = _Prepared(Run(model="pendulum", backend="cyrk", duration=duration, rtol=1e-10, atol=1e-12))
    formulation = prepared.formulation  # the right-hand side the run uses (llvmlite's)
    address, control = compiler(formulation).rhs_address(prepared.model, formulation.name), control_block()
    args = kernel_args(formulation, control)
    step = first_step(formulation.rhs, prepared.y0, duration, method="RK45", rtol=1e-10, atol=1e-12)

    def floor() -> tuple[float, int]:
        started = time.perf_counter()
        result = nbsolve2_ivp(address, (0.0, duration), prepared.y0, "RK45", args=args, rtol=1e-10, atol=1e-12,
                              first_step=step)
        seconds, steps = time.perf_counter() - started, int(result.steps_taken)
        result.free()
        return seconds, steps

    def driftlab() -> tuple[float, int]:
        started = time.perf_counter()
        outcome = execute(prepared, lambda rows: None)
        return time.perf_counter() - started, outcome.stats["steps"]

    floor(), driftlab()  # nbsolve2_ivp compiles on its first call; the row kernel loads
    best = {}
    for name, measure in (("floor", floor), ("driftlab", driftlab)):
        times, steps = zip(*(measure() for _ in range(repeat)))
        best[name] = (min(times), steps[0])
    assert best["floor"][1] == best["driftlab"][1], best  # the same steps
    steps = best["driftlab"][1]
    ours, theirs = best["driftlab"][0] / steps * 1e6, best["floor"][0] / steps * 1e6
    return {"benchmark": "time per step, cyrk run vs nbsolve2_ivp", "driftlab": ours, "baseline": theirs, "unit": "us",
            "ratio": theirs / ours, "against": f"CyRK's nbsolve2_ivp, the same rhs and first step (pendulum "
                                               f"{duration:g} s rtol 1e-10, {steps} steps; the run includes every "
                                               f"step's recorded columns, not the file)"}


def run(quick: bool = False) -> list[dict]:
    with tempfile.TemporaryDirectory() as folder:
        rows = [end_to_end(200.0 if quick else 2000.0, Path(folder))]
        rows.append(help_time(3 if quick else 7))
        rows.append(per_step_against_nbsolve(100.0 if quick else 1000.0, 2 if quick else 5))
        rows += many_samples(1_000_000 if quick else 10_000_000, Path(folder))
    return rows


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(f"{row['benchmark']:<48} {row['driftlab']:10.4g} {row['unit']:<3} {row['baseline']:10.4g} "
              f"{row['unit']:<3} {row['ratio']:6.2f}x  {row['against']}", flush=True)
