"""``projection`` on the compiled backend (``--backend cyrk``): CyRK has no hook between
steps, so the run is driftlab's own compiled RK45 loop (``simulate.compiled_projection``),
a block of steps at a time, with Python handing the samples on, reporting progress and
taking a stop between blocks. Only numba is needed, not CyRK.

The run starts as on the scipy backend: the initial state projected, the first step from
the shared rule (``first_step``), rtol no smaller than 100 machine epsilons; the counts
are the scipy backend's too (the rule's two evaluations, one at the start, six a step,
one after each correction).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from analyze.text import number
from simulate.backends import Outcome
from simulate.backends.first_step import EVALUATIONS, first_step
from simulate.errors import Interrupted, NumericalFailure
from simulate.formulations.base import Formulation

BLOCK_STEPS = 20_000  # steps per kernel call: a few ms, so that a stop is honoured at once
BLOCK_SAMPLES = 4096  # recorded samples per kernel call at most
MIN_RTOL = 100 * float(np.finfo(np.float64).eps)  # as scipy's and CyRK's solvers


def integrate(formulation: Formulation, y0: np.ndarray, duration: float, *, method: str, rtol: float,
              atol: float, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
    from simulate import compiled_projection as kernels  # numba only when this runs

    counts = np.zeros(3)  # [evaluations, steps, corrections]
    try:
        formulation.check_start(0.0, y0)
        y = np.array(formulation.project(0.0, y0), dtype=np.float64)
        step = first_step(formulation.rhs, y, duration, method=method, rtol=rtol, atol=atol)
        counts[0] = EVALUATIONS
    except NumericalFailure as failure:  # as on scipy: the run fails before its first sample
        return Outcome("failed", str(failure), _stats(counts))
    run_blocks = kernels.kernel(formulation.model)
    p = np.array(formulation.p, dtype=np.float64)
    f = np.empty_like(y)
    clock = np.array([0.0, step, 1.0, 0.0])  # [t, next step size, next grid index, grid points pending]
    stages, y_old, span = np.zeros((7, y.size)), np.zeros(y.size), np.zeros(3)
    out_t, out_y = np.empty(BLOCK_SAMPLES), np.empty((BLOCK_SAMPLES, y.size))
    messages = {kernels.TOO_SMALL_STEP: f"{method} gave up at t={{t}}: Required step size is less than "
                                        "spacing between numbers.",
                kernels.NOT_FINITE: "the state is not finite at t={t}",
                kernels.NOT_CONVERGED: "projection onto phi = 0 did not converge at t={t}",
                kernels.SINGULAR: "the projection's linear system is singular at t={t}"}
    try:
        _first_derivative(formulation, y, f, counts)
        on_samples(np.array([0.0]), y[None, :].copy())
        while clock[0] < duration or clock[3]:
            recorded, failure, t = run_blocks(y, f, clock, stages, y_old, span, p, max(rtol, MIN_RTOL), atol,
                                              duration, sample_dt or 0.0, BLOCK_STEPS, out_t, out_y, counts)
            if recorded:
                on_samples(out_t[:recorded].copy(), out_y[:recorded].copy())
            if failure:
                raise NumericalFailure(messages[failure].format(t=number(t)))
            if on_progress is not None:
                on_progress(float(clock[0]))
        return Outcome("ok", stats=_stats(counts))
    except NumericalFailure as failure:
        return Outcome("failed", str(failure), _stats(counts))
    except Interrupted as stop:
        return Outcome("interrupted", f"interrupted by {stop} at t={number(clock[0])}", _stats(counts))


def _first_derivative(formulation, y, f, counts) -> None:
    """``f = dy/dt`` at the start, by the formulation (one evaluation, as a scipy solver's)."""
    f[:] = formulation.rhs(0.0, y)
    counts[0] += 1
    if not np.all(np.isfinite(f)):
        raise NumericalFailure(f"the derivative is not finite at t=0: {f.tolist()}")


def _stats(counts) -> dict:
    return {"steps": int(counts[1]), "corrections": int(counts[2]), "nfev": int(counts[0]), "njev": 0, "nlu": 0}
