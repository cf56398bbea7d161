"""Parallel speed-up of a sweep: the same grid on 2 local worker processes against 1, timed
side by side in one run (wall time from start to the last recording and the index)."""

from __future__ import annotations

import os
import tempfile
import time

from simulate.run import Run
from simulate.sweep import Point, run_sweep

WORKERS = 2


def _grid(points: int, duration: float) -> list[Point]:
    """Pendulum runs of similar cost (projection at tight tolerances, various speeds)."""
    runs = [Run(model="pendulum", formulation="projection", parameters={"v0": 1.0 + 0.1 * i}, rtol=1e-8, atol=1e-11,
                duration=duration) for i in range(points)]
    return [Point(run, f"point{i:03d}.mcap") for i, run in enumerate(runs)]


def _wall_time(points: list[Point], workers: int) -> float:
    with tempfile.TemporaryDirectory(prefix="driftlab-bench-sweep-") as out:
        started = time.perf_counter()
        entries = run_sweep(points, out, workers=workers, progress=False)
        elapsed = time.perf_counter() - started
    assert all(entry["status"] == "ok" for entry in entries)
    return elapsed


def run(quick: bool = False) -> list[dict]:
    points, duration, repeat = (8, 20.0, 1) if quick else (16, 60.0, 3)
    grid = _grid(points, duration)
    _wall_time(grid[:WORKERS], WORKERS)  # start the fork server (it imports driftlab once) before timing
    one, two = [], []
    for _ in range(repeat):  # interleaved, so that a burst of load on the machine hits both
        one.append(_wall_time(grid, 1))
        two.append(_wall_time(grid, WORKERS))
    return [{"benchmark": f"sweep of {points} runs, {WORKERS} workers", "driftlab": min(two), "baseline": min(one),
             "unit": "s", "ratio": min(one) / min(two),
             "against": f"the same sweep on 1 worker process ({os.cpu_count()} cores here)"}]
