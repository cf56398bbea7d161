"""Independent reference solutions, written without the project's simulator."""

import numpy as np
from scipy.integrate import solve_ivp


def tight_solution(rhs, start, t_eval, rtol, atol) -> np.ndarray:
    """``y(t)`` for ``dy/dt = rhs(t, y)``, ``y(0) = start``, at the times ``t_eval`` (>= 0, in
    any order), by DOP853: an array of shape ``(len(start),) + t_eval.shape``."""
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.size and t_eval.min() < 0:
        raise ValueError("t_eval must be >= 0 (the motion starts at t = 0)")
    times, order = np.unique(t_eval, return_inverse=True)  # solve_ivp wants them sorted, once each
    start = np.asarray(start, dtype=float)
    if times.size == 0 or times[-1] == 0.0:
        states = np.repeat(start[:, None], times.size, axis=1)
    else:
        solution = solve_ivp(rhs, (0.0, times[-1]), start, method="DOP853", t_eval=times, rtol=rtol, atol=atol)
        if not solution.success:
            raise RuntimeError(f"solve_ivp failed: {solution.message}")
        states = solution.y
    return states[:, order.ravel()].reshape(start.shape + t_eval.shape)
