"""A backend written outside driftlab against its contract (``simulate.backends.base``):
scipy's public ``solve_ivp``, which integrates in one call. It runs the explicit
formulations that do not correct the state (``solve_ivp`` has no hook between steps, so
not ``projection``), by three of scipy's methods. tests/test_backend_contract.py registers
it with one line and runs it through ``simulate``."""

import numpy as np

from simulate.backends import grid_points
from simulate.backends.base import Backend, Integration
from simulate.errors import NumericalFailure


class SolveIvp(Backend):
    name = "solve-ivp"
    summary = "scipy's solve_ivp in one call (a backend of tests/)"
    kind = "ode"
    methods = ("RK45", "DOP853", "Radau")
    default_method = "DOP853"
    formulations = ("acceleration", "baumgarte", "velocity-naive")

    def solve(self, run: Integration) -> None:
        from scipy.integrate import solve_ivp

        formulation = run.formulation
        formulation.check_start(0.0, run.y0)
        grid = None if run.sample_dt is None else \
            np.concatenate(([0.0], grid_points(1, run.sample_dt, run.duration, finished=True)))
        solution = solve_ivp(formulation.rhs, (0.0, run.duration), run.y0, method=run.method, t_eval=grid,
                             rtol=run.rtol, atol=run.atol)
        run.stats = {"nfev": int(solution.nfev), "njev": int(solution.njev), "nlu": int(solution.nlu)}
        run.t = float(solution.t[-1])
        run.on_samples(solution.t, solution.y.T)  # a failed run's samples too
        if solution.status < 0:
            raise NumericalFailure(f"solve_ivp: {solution.message}")
        run.progress(run.t)
