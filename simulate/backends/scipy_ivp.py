"""The reference backend: scipy's own ``OdeSolver`` classes, stepped by hand.

This is the loop that ``solve_ivp`` runs, written out so that a formulation can correct
the state after every accepted step (projection), samples can be streamed to a
recording as they are computed, and a failure or an interruption leaves the samples
computed so far.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau
from scipy.integrate._ivp.rk import RungeKutta

from simulate.errors import NumericalFailure
from simulate.formulations.base import Formulation

METHODS = {cls.__name__: cls for cls in (RK45, RK23, DOP853, Radau, BDF, LSODA)}


@dataclass
class Outcome:
    status: str  # "ok" or "failed"
    reason: str = ""
    stats: dict[str, int] = field(default_factory=dict)
    diagnosis: str = ""  # what the formulation found (e.g. a singular system it carried on with)


def integrate(formulation: Formulation, y0: np.ndarray, duration: float, *, method: str, rtol: float,
              atol: float, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
    """Integrate from t = 0 to ``duration``. ``on_samples(t, y)`` receives the initial
    state, then every accepted step (or, with ``sample_dt``, the uniform grid points the
    step covered, from the solver's dense output)."""
    stats = {"steps": 0, "nfev": 0, "njev": 0, "nlu": 0, "restarts": 0}
    solver_class = METHODS[method]

    def start(t, y):
        return solver_class(formulation.rhs, t, y, duration, rtol=rtol, atol=atol)

    def add_solver_counts(solver):
        for key in ("nfev", "njev", "nlu"):
            stats[key] += getattr(solver, key)

    solver = None
    try:
        formulation.check_start(0.0, y0)
        y0 = _on_manifold(formulation, np.array([0.0]), y0[None, :])[0]
        solver = start(0.0, y0)
        on_samples(np.array([0.0]), y0[None, :])
        grid_index = 1  # the next grid point t = grid_index * sample_dt still to emit
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise NumericalFailure(f"{method} gave up at t={solver.t!r}: {message}")
            stats["steps"] += 1
            t, y = solver.t, solver.y
            if not np.all(np.isfinite(y)):
                raise NumericalFailure(f"the state is not finite at t={t!r}: {y.tolist()}")
            if sample_dt is not None:
                grid = _grid_points(grid_index, sample_dt, t, finished=solver.status == "finished")
                if grid.size:
                    on_samples(grid, _on_manifold(formulation, grid, solver.dense_output()(grid).T))
                    grid_index += grid.size
            corrected = formulation.project(t, y)
            if corrected is not None:
                y = corrected
                if solver.status == "running":
                    stats["restarts"] += 1
                    solver = _restart(solver, start, t, y, add_solver_counts)
            if sample_dt is None:
                on_samples(np.array([t]), y[None, :])
            if on_progress is not None:
                on_progress(t)
        add_solver_counts(solver)
        return Outcome("ok", stats=stats)
    except NumericalFailure as failure:
        if solver is not None:
            add_solver_counts(solver)
        return Outcome("failed", str(failure), stats)


def _on_manifold(formulation: Formulation, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Samples as the formulation corrects them (projection), otherwise as they are."""
    corrected = [formulation.project(ti, yi) for ti, yi in zip(t, y)]
    return np.array([yi if ci is None else ci for yi, ci in zip(y, corrected)])


def _restart(solver, start, t, y, add_solver_counts):
    """Go on from a corrected state. A Runge-Kutta solver keeps its step size: only its
    state and the derivative it reuses at the start of the next step (FSAL) change.
    Multistep and implicit solvers carry a history of the old trajectory, so they start
    afresh."""
    if isinstance(solver, RungeKutta):
        solver.y = y
        solver.f = solver.fun(t, y)
        return solver
    add_solver_counts(solver)
    return start(t, y)


def _grid_points(first_index: int, dt: float, t_new: float, finished: bool) -> np.ndarray:
    """The grid times ``k * dt`` from ``first_index`` on that the step to ``t_new`` covered
    (on the last step, with room for rounding, so that the end of the run is not lost)."""
    stop = t_new + (1e-9 * dt if finished else 0.0)
    times = np.arange(first_index, int(stop / dt) + 2) * dt
    return times[times <= stop]
