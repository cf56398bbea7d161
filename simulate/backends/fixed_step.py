"""The backend of the fixed-step formulations (``formulations.one_step``): their one-step
map applied ``duration / h`` times, in Python, or compiled with numba
(``backends.fixed_step_numba``) for the long runs such methods are made for.

The last step is shortened to end exactly at ``duration``. With ``sample_dt`` every
``round(sample_dt / h)``-th step is recorded (a fixed-step method has no dense output of
its own, and an interpolant would not keep the constraints).
"""

from __future__ import annotations

import math
import numpy as np

from analyze.text import number
from simulate.backends.base import Backend, Integration
from simulate.errors import NumericalFailure, UsageError
from simulate.formulations.one_step import OneStepFormulation

PROGRESS_EVERY = 1000  # steps between progress calls (each a safe point to stop at)
MAX_STEPS = 1e9  # more steps than this is surely a typo in --step


class FixedStep(Backend):
    name = "python"
    summary = "the fixed-step formulations' reference: their one-step map in Python"
    kind = "step"
    methods = ("fixed-step",)
    reference = True

    def check_plan(self, formulation: OneStepFormulation, duration: float, sample_dt: float | None) -> None:
        step_plan(duration, formulation.step_size, sample_dt)

    def solve(self, run: Integration) -> None:
        formulation, duration = run.formulation, run.duration
        h = formulation.step_size
        steps, every = step_plan(duration, h, run.sample_dt)
        n = formulation.n
        q, v = run.y0[:n].astype(float), run.y0[n:].astype(float)
        stats = run.stats = {"steps": 0}
        formulation.check_start(0.0, run.y0)
        run.on_samples(np.array([0.0]), run.y0[None, :])
        for index in range(steps):
            start, t = step_times(index, steps, duration, h)
            run.t = t
            q, v = formulation.step(start, t, q, v)
            stats["steps"] += 1
            if not (np.isfinite(q).all() and np.isfinite(v).all()):
                raise NumericalFailure(f"the state is not finite at t={number(t)}")
            if (index + 1) % every == 0 or index == steps - 1:
                run.on_samples(np.array([t]), np.concatenate((q, v))[None, :])
            if (index + 1) % PROGRESS_EVERY == 0:
                run.progress(t)

    def statistics(self, run: Integration) -> dict:
        return run.stats | {"nfev": int(getattr(run.formulation, "force_evaluations", 0)), "njev": 0, "nlu": 0}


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
