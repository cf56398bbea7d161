"""SUNDIALS IDA (variable-order BDF for implicit DAEs), through scikit-sundae, for the
formulations that keep the reactions as unknowns (``formulations.dae``).

The loop mirrors ``scipy_ivp``: one internal step at a time (or IDA's interpolation at
the points of a uniform grid), samples handed on as they are computed. scikit-sundae
reports no step counts, and its ``nfev`` leaves out the residual calls of IDA's
finite-difference Jacobian, so evaluations are counted here.

The residual is the formulation's own (Python) unless a subclass gives another
(``Ida.residual``): ``backends.ida_numba`` runs this same loop with its compiled residual.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from analyze.text import number
from simulate.backends.base import Backend, Integration
from simulate.errors import NumericalFailure
from simulate.formulations.dae import DaeFormulation

MAX_STEPS = 10_000_000  # a run this long has stalled: stop it rather than hang
# A run that records every step and reports no progress (a sweep's or a study's point) runs
# the whole horizon in one scikit-sundae call: its C loop, the same steps as one call a step
# in a third of the time (docs/benchmarks.md), every step held in memory until the end. Past
# this many residual calls per entry of Y (about 64 MB of steps) it starts again one step a
# call, which streams.
AT_ONCE_CALLS = 4_000_000
BLOCK = 4096  # samples handed on at a time


class Ida(Backend):
    name = "ida"
    summary = "the DAEs' default: SUNDIALS IDA through scikit-sundae"
    kind = "dae"
    methods = ("IDA",)
    # IDA's error norm squares error / atol: for errors up to 1e6 (the largest state allowed)
    # that stays finite only for atol > 1e6 / sqrt(max float) ~ 1e-148 (below, IDA fails at
    # t = 0 with a message about tstop); 1e-140 leaves a margin
    atol_range = (1e-140, 1e3)
    reference = True

    def residual(self, formulation: DaeFormulation) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], bool]:
        """``residual(t, Y, Yp, res)``: fills ``res`` with the formulation's residual and
        says whether it is finite (here the formulation's own, in Python)."""
        return _with_finite_check(formulation.residual)

    def load(self) -> None:
        import sksundae.ida  # noqa: F401

    def solve(self, run: Integration) -> None:
        """Every internal step of IDA's (or its interpolation at the ``sample_dt`` grid) to
        ``on_samples``, a progress report after each."""
        from sksundae.ida import IDA

        formulation, duration, sample_dt = run.formulation, run.duration, run.sample_dt
        stats = run.stats = {"nfev": 0}
        state_size = 2 * formulation.n
        fill = self.residual(formulation)
        most_calls = [None]  # while a run goes at once: its limit of residual calls

        def counted(t, Y, Yp, res):
            stats["nfev"] += 1
            if not fill(t, Y, Yp, res):  # IDA would shrink its step on NaN for ever: stop here
                raise NumericalFailure(f"the residual is not finite at t={number(t)}")
            if most_calls[0] is not None and stats["nfev"] > most_calls[0]:
                raise _TooLong

        try:
            formulation.check_start(0.0, run.y0)
            Y0, Yp0 = formulation.consistent_start(0.0, run.y0)

            def started():
                solver = IDA(counted, rtol=run.rtol, atol=formulation.absolute_tolerances(run.atol),
                             algebraic_idx=formulation.algebraic_indices, max_num_steps=100_000)
                return solver, _checked(solver.init_step(0.0, Y0, Yp0), run)

            solver, result = started()
            run.on_samples(np.array([0.0]), run.y0[None, :])
            if sample_dt is None and run.on_progress is None:
                most_calls[0] = AT_ONCE_CALLS // Y0.size
                try:
                    return _every_step_at_once(solver, Y0, Yp0, duration, state_size, run.on_samples, stats)
                except (_TooLong, _ResidualFailed):  # the loop streams, and records the steps before a failure
                    stats["nfev"], most_calls[0] = 0, None
                    solver, result = started()
            if sample_dt is None:  # IDA's one-step mode: every internal step, counted here
                stats["steps"] = 0
                t = 0.0
                while t < duration:
                    result = _checked(solver.step(duration, method="onestep", tstop=duration), run)
                    t = float(result.t)
                    stats["steps"] += 1
                    if stats["steps"] > MAX_STEPS:
                        raise NumericalFailure(f"IDA took more than {MAX_STEPS} steps by t={number(t)}")
                    run.on_samples(np.array([t]), result.y[None, :state_size])
                    run.progress(t)
            else:  # IDA's interpolation at each grid point (its step count is not reported)
                for t in np.arange(1, int(duration / sample_dt * (1 + 1e-12)) + 1) * sample_dt:
                    result = _checked(solver.step(min(t, duration)), run)
                    run.on_samples(np.array([result.t]), result.y[None, :state_size])
                    run.progress(float(result.t))
            stats["njev"] = int(result.njev)
        except NumericalFailure:
            raise
        except RuntimeError as error:  # scikit-sundae raises these from IDA's setup
            raise NumericalFailure(f"IDA: {error}") from None


class _TooLong(Exception):
    """A run at once has made ``AT_ONCE_CALLS`` residual calls: it goes on one step a call."""


class _ResidualFailed(Exception):
    """The residual failed in a run at once: it runs again one step a call, to that failure."""


def _every_step_at_once(solver, Y0: np.ndarray, Yp0: np.ndarray, duration: float, state_size: int,
                        on_samples: Callable[[np.ndarray, np.ndarray], None], stats: dict) -> None:
    """Every internal step to ``duration`` in one call (IDA's one-step mode to tstop, as the
    loop), handed on in blocks; the samples, counts and failures are the loop's: a state
    that is not finite, or IDA's failure, ends the run after the last good step (a failing
    residual raises ``_ResidualFailed``)."""
    try:
        result = solver.solve(np.array([0.0, duration]), Y0, Yp0)
    except NumericalFailure:  # from the residual: the steps before it are lost with the call
        raise _ResidualFailed from None
    t, y = result.t[1:], result.y[1:, :state_size]
    finite = np.isfinite(y).all(axis=1)
    good = len(t) if finite.all() else int(np.argmin(finite))
    for start in range(0, good, BLOCK):
        on_samples(t[start:min(good, start + BLOCK)], y[start:min(good, start + BLOCK)])
    stats["steps"] = good
    if good < len(t):
        raise NumericalFailure(f"the state is not finite at t={number(t[good])}")
    if not result.success:
        raise NumericalFailure(f"IDA failed at t={number(result.t[-1])}: {result.message}")
    stats["njev"] = int(result.njev)


def _with_finite_check(residual: Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]):
    """``residual`` (which fills ``res``), also telling whether it filled it with finite numbers."""
    def checked(t, Y, Yp, res) -> bool:
        residual(t, Y, Yp, res)
        return np.isfinite(res).all()
    return checked


def _checked(result, run: Integration):
    run.t = float(result.t)  # where an interruption is reported
    if not result.success:
        raise NumericalFailure(f"IDA failed at t={number(result.t)}: {result.message}")
    if not np.all(np.isfinite(result.y)):
        raise NumericalFailure(f"the state is not finite at t={number(result.t)}")
    return result


integrate = Ida().integrate  # the module's entry point, for callers that hold the module
