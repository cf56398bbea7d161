"""SUNDIALS IDA with the DAE residual compiled by numba: ``--backend ida-numba``.

The same loop as ``backends.ida`` (the same IDA settings, evaluation count, progress
reports, interruption and failures); only the residual differs: ``ggl``'s or
``velocity``'s, compiled from the model's own functions (``simulate.kernels.templates``), which
is where a run on ``ida`` spends most of its time. It is the same equations, so the runs
agree to within the tolerance, not bit for bit (numpy's matrix products there, loops
here). The recorded rows are compiled too: the index-1 reactions that the DAE
formulations record, computed by the kernel of ``acceleration``'s rows.
numba is imported on the first run, so choosing another backend costs nothing.

A run that records every step (no ``sample_dt``) goes without scikit-sundae's Python
interface: IDA calls the compiled residual as a C function (``backends.sundials_api``, set up
as scikit-sundae sets it up: the same steps, bit for bit), a tenth of the cost per
step, and the steps stream in blocks.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from analyze.text import number
from simulate.backends.base import Integration, NumbaVariant
from simulate.backends.ida import BLOCK, MAX_STEPS, Ida
from simulate.errors import NumericalFailure
from simulate.formulations.base import Formulation
from simulate.formulations.dae import DaeFormulation


class IdaNumba(NumbaVariant, Ida):
    name = "ida-numba"
    summary = "IDA with the DAEs' residual compiled with numba: several times faster"
    kernel = "residual"  # the DAEs whose kernels declare a compiled residual (simulate.kernels.templates._dae_residual)

    def residual(self, formulation: DaeFormulation) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], bool]:
        from simulate.kernels.templates import dae_residual_function

        return dae_residual_function(formulation)

    def solve(self, run: Integration) -> None:
        if run.sample_dt is None:
            from simulate.backends import sundials_api

            try:
                sundials_api.api()
            except sundials_api.Unavailable:
                pass  # scikit-sundae's libraries are not as expected: its Python interface
            else:
                return _every_step(run)
        return super().solve(run)

    def block_rows(self, formulation: Formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
        """The recorded columns of a block of samples, compiled (``simulate.kernels.templates``)."""
        from simulate.kernels.templates import sample_rows_function

        return sample_rows_function(formulation.model, formulation)


def _every_step(run: Integration) -> None:
    """Every internal step of IDA to ``run.duration`` with the compiled residual called from
    C, in a compiled loop, handed on in blocks of ``BLOCK``; the samples, counts and failures
    are those of ``Ida.solve`` (a run at once where it reports no progress, one step a call
    where it does: a step at which IDA fails is recorded only at once, as scikit-sundae's
    at-once call keeps it)."""
    from simulate.backends.sundials_api import Solver, message
    from simulate.kernels import templates

    formulation, duration = run.formulation, run.duration
    stats = run.stats = {"nfev": 0}
    state_size = 2 * formulation.n
    at_once = run.on_progress is None
    try:
        formulation.check_start(0.0, run.y0)
        Y0, Yp0 = formulation.consistent_start(0.0, run.y0)
        address, block = templates.dae_residual_callback(formulation)
        solver = Solver(address, block, Y0, Yp0, run.rtol, formulation.absolute_tolerances(run.atol),
                        formulation.algebraic_indices, 100_000, duration)
    except RuntimeError as error:  # from IDA's set-up, as scikit-sundae raises them
        raise NumericalFailure(f"IDA: {error}") from None
    stats["steps"] = 0
    try:
        run.on_samples(np.array([0.0]), run.y0[None, :])
        while True:
            # at most one step past MAX_STEPS (the one that fails the run); one a call with progress
            size = min(BLOCK if at_once else 1, MAX_STEPS + 1 - stats["steps"])
            times, states = np.empty(size), np.empty((size, state_size))
            count, flag, why = solver.steps(times, states)
            stats["nfev"] = int(block[0])
            t = run.t = float(solver.t[0])
            if why == templates.STEPS_IDA_FAILED and at_once and count < size:  # kept, as at once
                times[count], states[count] = t, solver.y[:state_size]
                count += 1
            stats["steps"] += count
            if stats["steps"] > MAX_STEPS:
                run.on_samples(times[:count - 1], states[:count - 1])
                raise NumericalFailure(f"IDA took more than {MAX_STEPS} steps by t={number(t)}")
            if count:
                run.on_samples(times[:count], states[:count])
            if why == templates.STEPS_RESIDUAL_NOT_FINITE:  # the steps before it stand
                raise NumericalFailure(f"the residual is not finite at t={number(block[2])}")
            if why == templates.STEPS_STATE_NOT_FINITE:
                raise NumericalFailure(f"the state is not finite at t={number(t)}")
            if why == templates.STEPS_IDA_FAILED:
                raise NumericalFailure(f"IDA failed at t={number(t)}: {message(flag)}")
            if not at_once:  # each step handed on, then a safe point, as Ida.solve's loop
                run.progress(t)
            if why == templates.STEPS_DONE:
                break
        stats["njev"] = solver.jacobian_evaluations()
    finally:
        solver.free()


BACKEND = IdaNumba()
FORMULATIONS = BACKEND.formulations  # the built-in ones
integrate, refuse = BACKEND.integrate, BACKEND.refuse  # the module's entry points, for callers that hold the module
