"""The main job (the README's first command): ``simulate study`` then ``analyze report
recordings/study/``, each in a fresh process, against the source's method: its scipy
translation (``benchmarks.source_translation``, ``solve_ivp`` RK45 on the 5x5
``np.linalg.solve``) of the 2000 s pendulum at rtol 1e-10, also in a fresh process, in the
same run. The target: study + report cost at most the baseline (ratio >= 1). Measured in
CPU time, user + sys of each process tree (``benchmarks.cpu``): the study's worker
processes are counted, and a shared machine's load changes it far less than the wall time
(printed beside it). The claim is on a study with the kernel and model caches filled (every
study but a machine's first): every kernel and model of the study is loaded first on a
0.5 s run; ``python -m benchmarks.study --cold`` also measures a first study with empty
caches (numba and llvmlite compile, sympy derives: minutes of CPU time).

Then the default study against the same runs computed in memory without recording, in one
process: the ratio is what recording costs on top of the numerics (1.0 would be free); and
``simulate study`` on every core against ``--workers 1`` (the pendulum and the vehicle).
``--quick``: the main job of the pendulum alone (a smoke run: the baseline is the whole one)
and the in-memory comparison on the two loosest tolerances."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks.compiled import ROOT, TRANSLATION
from benchmarks.cpu import Cost, cost
from simulate import study
from simulate.run import record, simulate

BASELINE_DURATION = 2000.0  # s of the pendulum at rtol 1e-10: 184,250 steps


def _timed(job) -> float:
    started = time.perf_counter()
    job()
    return time.perf_counter() - started


WARM_UP = """
import sys
from simulate.run import Run, simulate
from simulate.study import study_runs
seen = set()
for run, _ in study_runs(sys.argv[1:] or None):
    key = (run.model, run.formulation, tuple(sorted(run.formulation_options.items())), run.backend)
    if key not in seen:  # each kernel compiled (an empty cache) or loaded, each model derived, once
        seen.add(key)
        simulate(Run(model=run.model, formulation=run.formulation, formulation_options=run.formulation_options,
                     backend=run.backend, rtol=run.rtol, duration=0.5))
"""


def main_job(quick: bool = False, cold: bool = False) -> list[dict]:
    """Study and report (each a fresh process), and the baseline; the caches filled first
    (``WARM_UP``: every kernel and model of the study once, on a 0.5 s run), or, ``cold``,
    also the first study with empty caches."""
    python = sys.executable
    models = ["pendulum"] if quick else []
    with tempfile.TemporaryDirectory(prefix="driftlab-bench-main-") as folder:
        out = Path(folder)
        baseline = cost([python, "-c", TRANSLATION, f"{BASELINE_DURATION:g}"], cwd=ROOT)
        study_command = [python, "-m", "simulate.cli", "study", *(["--models", *models] if models else []),
                         "--out", str(out / "study")]
        env = None
        if cold:  # a fresh machine's first study: numba and llvmlite compile, sympy derives
            env = {"NUMBA_CACHE_DIR": str(out / "numba-cache"), "DRIFTLAB_CACHE": str(out / "driftlab-cache")}
            first = cost(study_command, env=env)
        else:
            cost([python, "-c", WARM_UP, *models], env=env)
        again = cost(study_command, env=env)
        report = cost([python, "-m", "analyze.cli", "report", str(out / "study"), "--out", str(out / "report")],
                      env=env)
        runs = len(list((out / "study").glob("*.mcap")))
    scope = f"{runs} runs (pendulum only, --quick)" if quick else f"{runs} runs"
    against = f"the source's scipy translation, pendulum {BASELINE_DURATION:g} s rtol 1e-10, fresh process"

    def row(name: str, ours: Cost, note: str = "") -> list[dict]:
        return [{"benchmark": f"{name}, CPU", "driftlab": ours.cpu, "baseline": baseline.cpu, "unit": "s",
                 "ratio": baseline.cpu / ours.cpu, "against": f"{against}: user+sys{note}"},
                {"benchmark": f"{name}, wall", "driftlab": ours.wall, "baseline": baseline.wall, "unit": "s",
                 "ratio": baseline.wall / ours.wall, "against": f"{against}: wall (context: the machine is shared)"}]

    both = Cost(cpu=again.cpu + report.cpu, wall=again.wall + report.wall)
    rows = (row(f"simulate study + analyze report, {scope}", both, " (target ratio >= 1)")
            + row(f"simulate study, {scope}, caches filled", again)
            + row(f"analyze report of the study, {scope}", report))
    return rows + (row(f"simulate study, {scope}, caches empty", first, " (a fresh machine's first study)")
                   if cold else [])


def run(quick: bool = False) -> list[dict]:
    return main_job(quick) + recording_cost(quick)


def recording_cost(quick: bool, models: list[str] | None = None) -> list[dict]:
    runs = study.study_runs(models)
    if quick:  # the two loosest tolerances only
        runs = [(run, name) for run, name in runs if run.rtol is not None and run.rtol >= 1e-4]
    with tempfile.TemporaryDirectory(prefix="driftlab-bench-study-") as out:
        recorded = _timed(lambda: [record(run, Path(out) / name) for run, name in runs])
    in_memory = _timed(lambda: [simulate(run) for run, _ in runs])
    rows = [{"benchmark": f"default study, {len(runs)} runs, end to end", "driftlab": recorded,
             "baseline": in_memory, "unit": "s", "ratio": in_memory / recorded,
             "against": "the same runs in memory, not recorded"}]
    return rows if quick else rows + [workers_against_one("pendulum,vehicle")]


def workers_against_one(models: str) -> dict:
    def study_cli(*workers: str) -> float:
        with tempfile.TemporaryDirectory(prefix="driftlab-bench-study-") as out:
            command = [sys.executable, "-m", "simulate.cli", "study", "--models", models, "--out", f"{out}/s", *workers]
            return _timed(lambda: subprocess.run(command, check=True, capture_output=True))
    every_core, one = study_cli(), study_cli("--workers", "1")
    return {"benchmark": f"simulate study --models {models}, {os.cpu_count()} workers", "driftlab": every_core,
            "baseline": one, "unit": "s", "ratio": one / every_core, "against": "the same study with --workers 1"}


if __name__ == "__main__":
    for row in main_job(quick="--quick" in sys.argv, cold="--cold" in sys.argv):
        print(f"{row['benchmark']:<58} {row['driftlab']:8.4g} {row['unit']} {row['baseline']:8.4g} {row['unit']} "
              f"{row['ratio']:6.2f}x  {row['against']}", flush=True)
