"""The compiled backend: the formulation's right-hand side compiled with numba
(``simulate.compiled``), integrated by CyRK's C++ Runge-Kutta solvers.

CyRK's RK45 is scipy's, step for step: the same tableau, error norm, step-size control
and first-step choice, so the two backends take the same steps (the tests check it).
The whole integration is one C++ call, which is what makes it fast and also why
``projection`` is refused: there is no hook between steps to correct the state.

The solver is called through CyRK's C API with ctypes, from Python, rather than through
``nbsolve2_ivp``: that function is itself numba-compiled with the API's addresses as
constants, which numba cannot cache, and costs seconds of compilation in every process.
numba and CyRK are imported on the first run, so choosing another backend costs nothing.
"""

from __future__ import annotations

import ctypes
import importlib.util
from collections.abc import Callable

import numpy as np

from simulate.backends.scipy_ivp import Outcome, _grid_points
from simulate.errors import NumericalFailure, UsageError
from simulate.formulations.base import Formulation

KIND = "ode"
METHODS = ("RK45", "RK23", "DOP853")  # the explicit methods of CyRK that are also scipy's
DEFAULT_METHOD = "RK45"
FORMULATIONS = ("acceleration", "baumgarte", "velocity-naive")  # those simulate.compiled compiles
BLOCK = 4096  # samples handed on at a time, with a progress report after each block


def refuse(formulation_class: type[Formulation], method: str) -> None:
    """Raise ``UsageError`` for a formulation this backend cannot integrate."""
    formulation_name = formulation_class.name
    if formulation_name == "projection":
        raise UsageError("backend 'cyrk' cannot integrate formulation 'projection': CyRK's C++ solver runs "
                         "the whole integration in one call, with no hook after each step to correct the "
                         "state (use --backend scipy)")
    if formulation_name not in FORMULATIONS:
        raise UsageError(f"backend 'cyrk' has no compiled formulation {formulation_name!r} "
                         f"(it has: {', '.join(FORMULATIONS)}; use --backend scipy)")
    if importlib.util.find_spec("CyRK") is None or importlib.util.find_spec("numba") is None:
        raise UsageError("backend 'cyrk' needs CyRK and numba: pip install 'driftlab[fast]'")


def integrate(formulation: Formulation, y0: np.ndarray, duration: float, *, method: str, rtol: float,
              atol: float, on_samples: Callable[[np.ndarray, np.ndarray], None],
              sample_dt: float | None = None, on_progress: Callable[[float], None] | None = None) -> Outcome:
    """As ``scipy_ivp.integrate``: the initial state and every accepted step (or the
    ``sample_dt`` grid, from dense output) go to ``on_samples``, after the solve."""
    refuse(type(formulation), method)
    from CyRK import get_error_message
    from CyRK.nb import numba_solver as api  # the ctypes bindings of CyRK's C API

    from simulate.compiled import kernel_args, rhs_address

    try:
        formulation.check_start(0.0, y0)
    except NumericalFailure as failure:  # as on scipy: the run fails before its first sample
        return Outcome("failed", str(failure), {"steps": 0, "corrections": 0, "nfev": 0, "njev": 0, "nlu": 0})
    address = rhs_address(formulation.model, formulation.name)
    y0 = np.ascontiguousarray(y0, dtype=np.float64)
    args = kernel_args(formulation)
    rtols, atols, no_t_eval = np.array([rtol]), np.array([atol]), np.empty(0)
    result = api.c_numba_cysolve_ivp(
        address, 0.0, float(duration), y0.ctypes.data, y0.size, int(api.find_ode_method_int(method)),
        0, 0,  # expected size (0: CyRK guesses), extra outputs
        args.ctypes.data, args.nbytes, 0, 2000,  # max steps (0: no limit), max RAM [MB]
        sample_dt is not None, no_t_eval.ctypes.data, 0,  # dense output for the grid; no t_eval
        None, None, 0,  # pre-evaluation hook, events
        rtols.ctypes.data, 1, atols.ctypes.data, 1, np.inf, 0.0,  # max step, first step (0: CyRK's = scipy's)
        True)  # keep the solver: the dense output needs it
    if not result:
        raise MemoryError("CyRK could not allocate its solver")
    try:
        size, steps = api.c_get_size(result), api.c_get_steps(result)
        t = np.ctypeslib.as_array(api.c_get_t_ptr(result), (size,)).copy()
        y = np.ctypeslib.as_array(api.c_get_y_ptr(result), (size, api.c_get_num_dy(result))).copy()
        counter = ctypes.cast(api.c_get_args_ptr(result), ctypes.POINTER(ctypes.c_double))[args.size - 1]
        stats = {"steps": int(steps), "corrections": 0, "nfev": int(counter), "njev": 0, "nlu": 0}
        # CyRK may store the step it failed on (NaN from a singular system, say): keep the
        # states before the first non-finite one (y0 is finite, so at least y0)
        finite = np.all(np.isfinite(y), axis=1)
        kept = size if finite.all() else int(np.argmin(finite))
        t, y = t[:kept], y[:kept]
        reason = ""
        if not api.c_get_success(result):
            reason = f"CyRK {method} gave up after t={float(t[-1])!r}: {get_error_message(api.c_get_status(result))}"
        elif kept < size:
            reason = f"the state is not finite after t={float(t[-1])!r}"
        if sample_dt is not None:
            grid = _grid_points(1, sample_dt, float(t[-1]), finished=not reason)
            dense = np.empty(grid.size * y0.size)
            if grid.size:
                grid = np.ascontiguousarray(grid)
                api.c_call_vec(result, grid.ctypes.data, grid.size, dense.ctypes.data)
            t, y = np.concatenate(([0.0], grid)), np.vstack((y0, dense.reshape(grid.size, y0.size)))
    finally:
        api.c_free(result)
    for start in range(0, t.size, BLOCK):
        on_samples(t[start:start + BLOCK], y[start:start + BLOCK])
        if on_progress is not None:
            on_progress(float(t[min(start + BLOCK, t.size) - 1]))
    return Outcome("failed", reason, stats) if reason else Outcome("ok", stats=stats)
