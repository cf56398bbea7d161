"""End to end: the default study (``simulate study``: every model x formulation x the rtol
ladder, recorded to MCAP) against the same runs computed in memory without recording, in
one run: the ratio is what recording costs on top of the numerics (1.0 would be free); and
``simulate study`` on every core against ``--workers 1`` (the pendulum and the vehicle)."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from simulate import study
from simulate.run import record, simulate


def _timed(job) -> float:
    started = time.perf_counter()
    job()
    return time.perf_counter() - started


def run(quick: bool = False) -> list[dict]:
    runs = study.study_runs()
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
