"""The backend of the fixed-step formulations (``formulations.one_step``): their one-step
map applied ``duration / h`` times, in Python, or compiled with numba
(``backends.fixed_step_numba``) for the long runs such methods are made for.

The last step is shortened to end exactly at ``duration``. With ``sample_dt`` every
``round(sample_dt / h)``-th step is recorded (a fixed-step method has no dense output of
its own, and an interpolant would not keep the constraints).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from analyze.text import number
from simulate.backends import Outcome
from simulate.errors import Interrupted, NumericalFailure, UsageError
from simulate.formulations.one_step import OneStepFormulation

KIND = "step"
METHODS = ("fixed-step",)
DEFAULT_METHOD = "fixed-step"
PROGRESS_EVERY = 1000  # steps between progress calls (each a safe point to stop at)
MAX_STEPS = 1e9  # more steps than this is surely a typo in --step


def step_plan(duration: float, h: float, sample_dt: float | None) -> tuple[int, int]:
    """(number of steps, record every how many) for a run; the last step may be shorter."""
    if h > duration:
        raise UsageError(f"step must be at most the duration ({duration:g} s), got {h!r}")
    if duration / h > MAX_STEPS:
        raise UsageError(f"step {h!r} would take more than {MAX_STEPS:g} steps over {duration:g} s")
    steps = math.ceil(duration / h * (1 - 1e-12))
    every = 1 if sample_dt is None else max(1, round(sample_dt / h))
    return steps, every


def step_times(index: int, steps: int, duration: float, h: float) -> tuple[float, float]:
    """(start, end) of step ``index``: ``k h``, not a running sum (which would drift by
    round-off over millions of steps); the last one ends at ``duration``."""
    return index * h, (duration if index == steps - 1 else (index + 1) * h)


def integrate(formulation: OneStepFormulation, y0: np.ndarray, duration: float, *, method: str, rtol: float | None,
              atol: float | None, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
    h = formulation.step_size
    steps, every = step_plan(duration, h, sample_dt)
    n = formulation.n
    q, v = y0[:n].astype(float), y0[n:].astype(float)
    stats = {"steps": 0}
    t = 0.0
    try:
        formulation.check_start(0.0, y0)
        on_samples(np.array([0.0]), y0[None, :])
        for index in range(steps):
            start, t = step_times(index, steps, duration, h)
            q, v = formulation.step(start, t, q, v)
            stats["steps"] += 1
            if not (np.isfinite(q).all() and np.isfinite(v).all()):
                raise NumericalFailure(f"the state is not finite at t={number(t)}")
            if (index + 1) % every == 0 or index == steps - 1:
                on_samples(np.array([t]), np.concatenate((q, v))[None, :])
            if on_progress is not None and (index + 1) % PROGRESS_EVERY == 0:
                on_progress(t)
        return Outcome("ok", stats=_counted(stats, formulation))
    except NumericalFailure as failure:
        return Outcome("failed", str(failure), _counted(stats, formulation))
    except Interrupted as stop:
        return Outcome("interrupted", f"interrupted by {stop} at t={number(t)}", _counted(stats, formulation))


def _counted(stats: dict, formulation) -> dict:
    return stats | {"nfev": int(getattr(formulation, "force_evaluations", 0)), "njev": 0, "nlu": 0}
