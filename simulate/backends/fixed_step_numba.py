"""The fixed-step formulations compiled with numba: ``--backend numba``.

The same steps as ``backends.fixed_step`` (the formulation's Python ``step``), written once
more as a numba kernel over the model's own compiled functions (``simulate.kernels.templates``): a
model needs no compiled code of its own. The kernel runs a block of steps at a time and
writes the recorded samples into arrays; between blocks Python hands them on, reports
progress and may stop the run, so a run of millions of steps can still be interrupted.
Failures come back as a code (numba kernels do not raise our exceptions) and are raised
here with the same messages as in Python.
"""

from __future__ import annotations

import numpy as np

from analyze.text import number
from simulate.backends.base import Integration, NumbaVariant
from simulate.backends.fixed_step import FixedStep, step_plan
from simulate.errors import NumericalFailure
from simulate.formulations.one_step import NEWTON_ITERATIONS

BLOCK_STEPS = 20_000  # steps per kernel call: a few ms, so that a stop is honoured at once
# the kernels' failure codes after the formulation's own (its kernels' failures: 1, 2)
FAILED = {3: "a linear system of the step is singular", 4: "the state is not finite"}


class NumbaFixedStep(NumbaVariant, FixedStep):
    name = "numba"
    summary = "the fixed-step formulations compiled with numba, for long runs"
    kernel = "step"  # the fixed-step formulations whose kernels declare a step template (simulate.kernels.steps)

    def solve(self, run: Integration) -> None:
        from simulate.kernels.steps import kernel  # numba only when this backend runs

        formulation, duration = run.formulation, run.duration
        h = formulation.step_size
        steps, every = step_plan(duration, h, run.sample_dt)
        run_blocks = kernel(formulation.model, formulation.name)
        n = formulation.n
        state = run.y0.astype(float).copy()
        p = np.array(formulation.p, dtype=float)
        counts = run.stats = np.zeros(2)  # [force evaluations, steps]
        carry = np.zeros(1 + formulation.n)  # [valid, the last force of a block]: the next block starts with it
        out_t = np.empty(BLOCK_STEPS // every + 2)
        out_y = np.empty((out_t.size, 2 * n))
        run.on_samples(np.array([0.0]), run.y0[None, :])
        for first in range(0, steps, BLOCK_STEPS):
            last = min(first + BLOCK_STEPS, steps)
            recorded, failure, t = run_blocks(state, p, h, duration, first, last, steps, every, NEWTON_ITERATIONS,
                                              out_t, out_y, counts, carry)
            run.t = t
            if recorded:
                run.on_samples(out_t[:recorded].copy(), out_y[:recorded].copy())
            if failure:
                failures = formulation.kernels.failures
                what = failures[failure - 1] if failure <= len(failures) else FAILED[failure]
                raise NumericalFailure(f"{what} at t={number(t)}" + (f" (step {number(h)} too large?)" if failure < 3 else ""))
            run.progress(t)

    def statistics(self, run: Integration) -> dict:
        counts = run.stats
        return {"steps": int(counts[1]), "nfev": int(counts[0]), "njev": 0, "nlu": 0}
