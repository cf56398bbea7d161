"""Parallel speed-up of a sweep: the same grid on 2 local worker processes against 1, timed
side by side in one run (wall time from start to the last recording and the index).

What 2 processes can gain depends on what else the shared machine runs at the moment, so
the same repetitions also time plain CPU-bound tasks (no driftlab, no I/O) on 2 processes
against 1: the machine's own ceiling for the sweep's speed-up, measured alongside it."""

from __future__ import annotations

import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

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


def _busy(n: int) -> int:
    total = 0
    for i in range(n):
        total += i * i % 7
    return total


def _busy_wall_time(tasks: int, workers: int) -> float:
    """Wall time of ``tasks`` equal CPU-bound tasks (~0.2 s each) on a pool of ``workers``."""
    with ProcessPoolExecutor(workers) as pool:
        started = time.perf_counter()
        list(pool.map(_busy, [3_000_000] * tasks))
        return time.perf_counter() - started


def run(quick: bool = False) -> list[dict]:
    points, duration, repeat = (8, 20.0, 1) if quick else (16, 60.0, 5)  # the best of 5: the machine is shared
    grid = _grid(points, duration)
    _wall_time(grid[:WORKERS], WORKERS)  # start the fork server (it imports driftlab once) before timing
    one, two, busy_one, busy_two = [], [], [], []
    for _ in range(repeat):  # interleaved, so that a burst of load on the machine hits all of them
        one.append(_wall_time(grid, 1))
        two.append(_wall_time(grid, WORKERS))
        busy_one.append(_busy_wall_time(points, 1))
        busy_two.append(_busy_wall_time(points, WORKERS))
    ceiling = min(busy_one) / min(busy_two)
    return [{"benchmark": f"sweep of {points} runs, {WORKERS} workers", "driftlab": min(two), "baseline": min(one),
             "unit": "s", "ratio": min(one) / min(two),
             "against": f"the same sweep on 1 worker process ({os.cpu_count()} cores here; the machine's "
                        f"ceiling in the same run: {ceiling:.2f}x)"},
            {"benchmark": f"{points} CPU-bound tasks, {WORKERS} processes", "driftlab": min(busy_two),
             "baseline": min(busy_one), "unit": "s", "ratio": ceiling,
             "against": "the same tasks on 1 process (no driftlab: what 2 processes can gain on this machine now)"}]
