"""SUNDIALS IDA (variable-order BDF for implicit DAEs), through scikit-sundae, for the
formulations that keep the reactions as unknowns (``formulations.dae``).

The loop mirrors ``scipy_ivp``: one internal step at a time (or IDA's interpolation at
the points of a uniform grid), samples handed on as they are computed. scikit-sundae
reports no step counts, and its ``nfev`` leaves out the residual calls of IDA's
finite-difference Jacobian, so evaluations are counted here.

The residual is the formulation's own (Python) unless the caller gives another:
``backends.ida_numba`` runs this same loop with its compiled residual.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from sksundae.ida import IDA

from analyze.text import number
from simulate.backends import Outcome
from simulate.errors import Interrupted, NumericalFailure
from simulate.formulations.dae import DaeFormulation

KIND = "dae"
METHODS = ("IDA",)
DEFAULT_METHOD = "IDA"
MAX_STEPS = 10_000_000  # a run this long has stalled: stop it rather than hang
# IDA's error norm squares error / atol: for errors up to 1e6 (the largest state allowed) that
# stays finite only for atol > 1e6 / sqrt(max float) ~ 1e-148 (below, IDA fails at t = 0 with
# a message about tstop); 1e-140 leaves a margin
ATOL_RANGE = (1e-140, 1e3)


def integrate(formulation: DaeFormulation, y0: np.ndarray, duration: float, *, method: str, rtol: float,
              atol: float, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None,
              residual: Callable[[float, np.ndarray, np.ndarray, np.ndarray], bool] | None = None) -> Outcome:
    """As ``scipy_ivp.integrate``. ``residual(t, Y, Yp, res)`` fills ``res`` with the
    formulation's residual and says whether it is finite (by default
    ``formulation.residual``, checked here)."""
    stats = {"nfev": 0}
    state_size = 2 * formulation.n
    fill = residual or _with_finite_check(formulation.residual)

    def counted(t, Y, Yp, res):
        stats["nfev"] += 1
        if not fill(t, Y, Yp, res):  # IDA would shrink its step on NaN for ever: stop here
            raise NumericalFailure(f"the residual is not finite at t={number(t)}")

    try:
        formulation.check_start(0.0, y0)
        Y0, Yp0 = formulation.consistent_start(0.0, y0)
        solver = IDA(counted, rtol=rtol, atol=formulation.absolute_tolerances(atol),
                     algebraic_idx=formulation.algebraic_indices, max_num_steps=100_000)
        result = _checked(solver.init_step(0.0, Y0, Yp0))
        on_samples(np.array([0.0]), y0[None, :])
        if sample_dt is None:  # IDA's one-step mode: every internal step, counted here
            stats["steps"] = 0
            t = 0.0
            while t < duration:
                result = _checked(solver.step(duration, method="onestep", tstop=duration))
                t = float(result.t)
                stats["steps"] += 1
                if stats["steps"] > MAX_STEPS:
                    raise NumericalFailure(f"IDA took more than {MAX_STEPS} steps by t={number(t)}")
                on_samples(np.array([t]), result.y[None, :state_size])
                if on_progress is not None:
                    on_progress(t)
        else:  # IDA's interpolation at each grid point (its step count is not reported)
            for t in np.arange(1, int(duration / sample_dt * (1 + 1e-12)) + 1) * sample_dt:
                result = _checked(solver.step(min(t, duration)))
                on_samples(np.array([result.t]), result.y[None, :state_size])
                if on_progress is not None:
                    on_progress(float(result.t))
        stats["njev"] = int(result.njev)
        return Outcome("ok", stats=stats)
    except NumericalFailure as failure:
        return Outcome("failed", str(failure), stats)
    except Interrupted as stop:
        return Outcome("interrupted", f"interrupted by {stop} at t={number(result.t)}", stats)
    except RuntimeError as error:  # scikit-sundae raises these from IDA's setup
        return Outcome("failed", f"IDA: {error}", stats)


def _with_finite_check(residual: Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]):
    """``residual`` (which fills ``res``), also telling whether it filled it with finite numbers."""
    def checked(t, Y, Yp, res) -> bool:
        residual(t, Y, Yp, res)
        return np.isfinite(res).all()
    return checked


def _checked(result):
    if not result.success:
        raise NumericalFailure(f"IDA failed at t={number(result.t)}: {result.message}")
    if not np.all(np.isfinite(result.y)):
        raise NumericalFailure(f"the state is not finite at t={number(result.t)}")
    return result
