"""The fixed-step formulations compiled with numba: ``--backend numba``.

The same steps as ``backends.fixed_step`` (the formulation's Python ``step``), written once
more as a numba kernel over the model's own compiled functions (``simulate.compiled``): a
model needs no compiled code of its own. The kernel runs a block of steps at a time and
writes the recorded samples into arrays; between blocks Python hands them on, reports
progress and may stop the run, so a run of millions of steps can still be interrupted.
Failures come back as a code (numba kernels do not raise our exceptions) and are raised
here with the same messages as in Python.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from analyze.text import number
from simulate.backends.fixed_step import DEFAULT_METHOD, KIND, METHODS, step_plan  # noqa: F401 (the backend's contract)
from simulate.backends import Outcome
from simulate.errors import Interrupted, NumericalFailure
from simulate.formulations.one_step import NEWTON_ITERATIONS, OneStepFormulation

BLOCK_STEPS = 20_000  # steps per kernel call: a few ms, so that a stop is honoured at once
FAILURES = {"rattle": {1: "RATTLE's position stage did not converge", 2: "RATTLE's velocity stage did not converge"},
            "lagrange-dalembert": {1: "the first kick did not converge", 2: "the second kick did not converge"}}
FAILED = {3: "a linear system of the step is singular", 4: "the state is not finite"}


def integrate(formulation: OneStepFormulation, y0: np.ndarray, duration: float, *, method: str, rtol, atol,
              on_samples: Callable[[np.ndarray, np.ndarray], None], sample_dt: float | None = None,
              on_progress: Callable[[float], None] | None = None) -> Outcome:
    from simulate.compiled_steps import kernel  # numba only when this backend runs

    h = formulation.step_size
    steps, every = step_plan(duration, h, sample_dt)
    run_blocks = kernel(formulation.model, formulation.name)
    n = formulation.n
    state = y0.astype(float).copy()
    p = np.array(formulation.p, dtype=float)
    counts = np.zeros(2)  # [force evaluations, steps]
    carry = np.zeros(1 + formulation.n)  # [valid, the last force of a block]: the next block starts with it
    out_t = np.empty(BLOCK_STEPS // every + 2)
    out_y = np.empty((out_t.size, 2 * n))
    t = 0.0
    try:
        on_samples(np.array([0.0]), y0[None, :])
        for first in range(0, steps, BLOCK_STEPS):
            last = min(first + BLOCK_STEPS, steps)
            recorded, failure, t = run_blocks(state, p, h, duration, first, last, steps, every, NEWTON_ITERATIONS,
                                          out_t, out_y, counts, carry)
            if recorded:
                on_samples(out_t[:recorded].copy(), out_y[:recorded].copy())
            if failure:
                what = FAILURES[formulation.name].get(failure) or FAILED[failure]
                raise NumericalFailure(f"{what} at t={number(t)}"
                                       + (f" (step {number(h)} too large?)" if failure < 3 else ""))
            if on_progress is not None:
                on_progress(t)
        return Outcome("ok", stats=_stats(counts))
    except NumericalFailure as error:
        return Outcome("failed", str(error), _stats(counts))
    except Interrupted as stop:
        return Outcome("interrupted", f"interrupted by {stop} at t={number(t)}", _stats(counts))


def _stats(counts) -> dict:
    return {"steps": int(counts[1]), "nfev": int(counts[0]), "njev": 0, "nlu": 0}
