"""The reference backend: scipy's ``OdeSolver`` classes, stepped by hand.

This is the loop that ``solve_ivp`` runs, written out so that a formulation can correct
the state after every accepted step (projection), samples can be streamed to a
recording as they are computed, and a failure or an interruption leaves the samples
computed so far.

The explicit Runge-Kutta methods (RK23, RK45, DOP853) are ``explicit_rk``'s: scipy's
methods, in the floating-point operations of CyRK's, so that this backend and the cyrk
backend take the same steps bit for bit; Radau, BDF and LSODA are scipy's own classes.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.integrate
from scipy.integrate import BDF, Radau

from analyze.text import number, numbers
from simulate.backends import GRID_BLOCK, SCIPY_METHODS, Outcome, explicit_rk, grid_blocks, require_tested_version
from simulate.backends.first_step import ERROR_ESTIMATOR_ORDER, EVALUATIONS, first_step
from simulate.errors import Interrupted, NumericalFailure, UsageError
from simulate.formulations.base import Formulation

KIND = "ode"
METHODS = {name: explicit_rk.METHODS.get(name) or getattr(scipy.integrate, name) for name in SCIPY_METHODS}
DEFAULT_METHOD = "RK45"  # Dormand-Prince, as MATLAB's ode45
# methods that can go on from a state a formulation corrected (projection): LSODA keeps its
# history in Fortran, and a restart from scratch after every step would creep along at
# first order with tiny steps
CORRECTABLE = ("RK45", "RK23", "DOP853", "Radau", "BDF")


# scipy has no public way to go on from a corrected state (see _continue_from), so that
# one place writes solver attributes: the scipy versions it was tested with
INTERNALS_TESTED = ((1, 17), (1, 18))


def refuse(formulation_class: type[Formulation], method: str) -> None:
    """Raise ``UsageError`` for a combination this backend cannot integrate."""
    if formulation_class.corrects_state and method not in CORRECTABLE:
        raise UsageError(f"method {method!r} cannot continue from the states formulation "
                         f"{formulation_class.name!r} corrects (use one of {', '.join(CORRECTABLE)})")
    if formulation_class.corrects_state:
        require_tested_version("scipy", INTERNALS_TESTED, f"formulation {formulation_class.name!r}")


def integrate(formulation: Formulation, y0: np.ndarray, duration: float, *, method: str, rtol: float,
              atol: float, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
    """Integrate from t = 0 to ``duration``. ``on_samples(t, y)`` receives the initial
    state, then every accepted step (or, with ``sample_dt``, the uniform grid points the
    step covered, from the solver's dense output). ``on_progress(t)`` is called after
    every step, a safe point: it may raise ``Interrupted`` to end the run there."""
    stats = {"steps": 0, "corrections": 0}
    solver = None
    try:
        formulation.check_start(0.0, y0)
        y0 = _on_manifold(formulation, np.array([0.0]), y0[None, :])[0]
        solver = METHODS[method](formulation.rhs, 0.0, y0, duration, rtol=rtol, atol=atol,
                                 **_shared_first_step(formulation, y0, duration, method, rtol, atol, stats))
        _check_finite_start(formulation, solver, y0)
        on_samples(np.array([0.0]), y0[None, :])
        grid_index = 1  # the next grid point t = grid_index * sample_dt still to emit
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise NumericalFailure(f"{method} gave up at t={number(solver.t)}: {message}")
            stats["steps"] += 1
            t, y = solver.t, solver.y
            if not np.all(np.isfinite(y)):
                raise NumericalFailure(f"the state is not finite at t={number(t)}: {numbers(y)}")
            if sample_dt is not None:
                dense = None  # built only for a step that covers grid points
                for grid in grid_blocks(grid_index, sample_dt, t, finished=solver.status == "finished"):
                    dense = dense or solver.dense_output()
                    on_samples(grid, _on_manifold(formulation, grid, dense(grid).T))
                    grid_index += grid.size
                    if on_progress is not None and grid.size == GRID_BLOCK:  # a long step: a safe point within
                        on_progress(float(grid[-1]))
            corrected = formulation.project(t, y)
            if corrected is not None:
                y = corrected
                stats["corrections"] += 1
                _continue_from(solver, t, y)
            if sample_dt is None:
                on_samples(np.array([t]), y[None, :])
            if on_progress is not None:
                on_progress(t)
        return Outcome("ok", stats=_with_counts(stats, solver))
    except NumericalFailure as failure:
        return Outcome("failed", str(failure), _with_counts(stats, solver))
    except Interrupted as stop:
        return Outcome("interrupted", f"interrupted by {stop} at t={number(solver.t)}", _with_counts(stats, solver))


def _shared_first_step(formulation: Formulation, y0: np.ndarray, duration: float, method: str,
                       rtol: float, atol: float, stats: dict) -> dict:
    """``first_step=`` for the explicit Runge-Kutta methods, from the rule both backends
    use (``first_step``); the implicit ones keep scipy's own choice. The rule's
    evaluations are counted in ``stats["rule_nfev"]``."""
    if method not in ERROR_ESTIMATOR_ORDER:
        return {}
    stats["rule_nfev"] = EVALUATIONS
    return {"first_step": first_step(formulation.rhs, y0, duration, method=method, rtol=rtol, atol=atol)}


def _with_counts(stats: dict, solver) -> dict:
    """The step statistics with the evaluation counts: the solver's, plus the first-step
    rule's in ``nfev``."""
    counts = dict.fromkeys(("nfev", "njev", "nlu"), 0) if solver is None else \
        {key: int(getattr(solver, key)) for key in ("nfev", "njev", "nlu")}
    counts["nfev"] += stats.get("rule_nfev", 0)
    return {key: value for key, value in stats.items() if key != "rule_nfev"} | counts


def _on_manifold(formulation: Formulation, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Samples as the formulation corrects them (projection), otherwise as they are."""
    if not formulation.corrects_state:
        return y
    corrected = [formulation.project(ti, yi) for ti, yi in zip(t, y)]
    return np.array([yi if ci is None else ci for yi, ci in zip(y, corrected)])


def _continue_from(solver, t, y) -> None:
    """Make the solver go on from a corrected state, keeping what it learnt about step
    size and order. One-step solvers (Runge-Kutta, Radau) only need their state and the derivative
    they reuse at the next step replaced. BDF's history is a difference table whose first
    row is the current state: replacing that row shifts its interpolating polynomial by
    the correction. LSODA's state lives in Fortran (see ``CORRECTABLE``).

    scipy has no public API for this (a new solver from the corrected state would start
    again from a first step of its own choosing, and BDF from first order), so this is
    the one place that writes solver internals; ``refuse`` checks that the installed
    scipy is one it was tested with (``INTERNALS_TESTED``)."""
    if isinstance(solver, (*explicit_rk.METHODS.values(), Radau)):
        solver.y = y
        solver.f = solver.fun(t, y)
    elif isinstance(solver, BDF):
        solver.y = y
        solver.D[0] = y
    else:
        raise NumericalFailure(f"{type(solver).__name__} cannot continue from a corrected state")


def _check_finite_start(formulation: Formulation, solver, y0: np.ndarray) -> None:
    """A non-finite derivative or initial step size at the start would make ``step()`` retry
    for ever (a NaN step size never becomes too small): stop the run as failed instead."""
    derivative = formulation.rhs(0.0, y0)
    if not np.all(np.isfinite(derivative)):
        raise NumericalFailure(f"the derivative is not finite at t=0: {derivative.tolist()}")
    step_size = getattr(solver, "h_abs", 1.0)  # (LSODA chooses its own, in Fortran)
    if not np.isfinite(step_size):
        raise NumericalFailure(f"{type(solver).__name__} chose a non-finite first step size ({step_size!r})")
