"""CyRK's C API (its ``numba_c_api`` extension) through ctypes, without importing CyRK.

CyRK's package imports numba on import (its ``nbsolve_ivp``), 0.3 to 0.6 s, which a run
whose right-hand side llvmlite compiled (``simulate.kernels.llvm``) has no use for. The
extension is a shared library of plain C++ functions; this loads it with ctypes and looks
its functions up by their C++ symbol names. Those names spell each function's parameter
types, so a CyRK whose API changed fails here with the name of the function, not with a
crash; ``cyrk_backend.refuse`` checks the version too. These are CyRK's internals: this is
the one module that knows them. CyRK's own CPU check (its x86-64 wheels need AVX2 and FMA,
which its package checks on import, so that a CPU without them gets an explanation rather
than an illegal instruction) is run here before the library is loaded.
"""

from __future__ import annotations

import ctypes
import importlib.util
from functools import cache
from pathlib import Path

from simulate.backends import module_spec
from simulate.errors import UsageError

# CyRK's ODEMethod enumeration (cy/cysolver_api.pxd): the methods driftlab runs on CyRK
METHOD_NUMBERS = {"RK23": 3, "RK45": 4, "DOP853": 5}
_POINTER, _SIZE, _DOUBLE, _BOOL, _INT = ctypes.c_void_p, ctypes.c_size_t, ctypes.c_double, ctypes.c_bool, ctypes.c_int
_DOUBLES = ctypes.POINTER(ctypes.c_double)
# name -> (C++ symbol, result type, argument types)
_FUNCTIONS = {
    "solve": ("_Z17numba_cysolve_ivpPFvPddS_PcPFvS0_dS_S0_EEddS_m9ODEMethodmmS0_mmmbS_mS2_P5EventmS_mS_mddb", _POINTER,
              # diffeq, t_start, t_end, y0, y0_len, method, expected_size, num_extra, args, args_len,
              # max_num_steps, max_ram_MB, dense_output, t_eval, t_eval_len, pre_eval, events, events_len,
              # rtols, rtols_len, atols, atols_len, max_step, first_step, keep_solver
              [_POINTER, _DOUBLE, _DOUBLE, _POINTER, _SIZE, _INT, _SIZE, _SIZE, _POINTER, _SIZE, _SIZE, _SIZE, _BOOL,
               _POINTER, _SIZE, _POINTER, _POINTER, _SIZE, _POINTER, _SIZE, _POINTER, _SIZE, _DOUBLE, _DOUBLE, _BOOL]),
    "success": ("_Z20cysolver_get_successPv", _BOOL, [_POINTER]),
    "size": ("_Z17cysolver_get_sizePv", _SIZE, [_POINTER]),
    "num_dy": ("_Z19cysolver_get_num_dyPv", _SIZE, [_POINTER]),
    "steps": ("_Z24cysolver_get_steps_takenPv", _SIZE, [_POINTER]),
    "status": ("_Z19cysolver_get_statusPv", ctypes.c_int32, [_POINTER]),
    "t": ("_Z18cysolver_get_t_ptrPv", _DOUBLES, [_POINTER]),
    "y": ("_Z18cysolver_get_y_ptrPv", _DOUBLES, [_POINTER]),
    "call_vectorized": ("_Z28cysolver_call_call_vectorizePvPKdmPd", ctypes.c_int32,  # a CyrkErrorCodes
                        [_POINTER, _POINTER, _SIZE, _POINTER]),
    "t_now": ("_Z18cysolver_get_t_nowPv", _DOUBLE, [_POINTER]),  # of a kept solver: where it stopped
    "y_now": ("_Z22cysolver_get_y_now_ptrPv", _DOUBLES, [_POINTER]),
    "free": ("_Z13cysolver_freePv", None, [_POINTER]),
    "status_message": ("_Z34cysolver_get_status_message_bufferiPcm", None, [ctypes.c_int32, ctypes.c_char_p, _SIZE]),
}


# CyrkErrorCodes (cy/c_common.hpp): a solve that ended on its step budget (max_num_steps, or
# the one CyRK derives from max_ram_MB), which a segmented solve continues from
BUDGET_SPENT = (-52, -53)  # MAX_STEPS_USER_EXCEEDED, MAX_STEPS_SYSARCH_EXCEEDED
# CyRK 0.20's memory layout (offsetof, from its headers cysolution.hpp and cysolver.hpp). The C
# API reads t_now and y_now_ptr, but not the step size the solver would try next, which a solve
# continued in segments must start with to take the same steps; and it refuses the dense output
# of a call that ended on its budget of steps, whose steps are as good (check_layout verifies)
_SUCCESS_AT, _SOLVER_AT = 89, 280  # in CySolverResult: success (a bool), solver_uptr
_STEP_SIZE_AT, _T_NOW_AT, _Y_NOW_AT = 464, 608, 624  # in CySolverBase
_PROBE_FIRST_STEP, _PROBE_GROWTH = 0.25, 10.0  # y' = 0: no error, so the step grows by the largest factor
_PROBE_T = ctypes.c_double(0.125)  # within the probe's first step


class _Api:
    """The functions of ``_FUNCTIONS`` as attributes, each a ctypes function (which
    releases the GIL while it runs)."""

    NO_ERROR = 0  # CyrkErrorCodes::NO_ERROR, what call_vectorized returns when it interpolated

    def __init__(self, library: ctypes.CDLL):
        for name, (symbol, result, arguments) in _FUNCTIONS.items():
            try:
                function = library[symbol]
            except AttributeError:
                raise UsageError(f"backend 'cyrk': the installed CyRK has no {name} function of the C API "
                                 f"driftlab was written for ({symbol}); use --backend scipy") from None
            function.restype, function.argtypes = result, arguments
            setattr(self, name, function)

    def next_step_size(self, result: int) -> float:
        """The step size a kept solver (``keep_solver``) would try next: read from its memory
        at CyRK 0.20's offset, which ``check_layout`` verified in this process."""
        return ctypes.c_double.from_address(self._solver(result) + _STEP_SIZE_AT).value

    def allow_dense_output(self, result: int) -> None:
        """Let ``call_vectorized`` interpolate a call that ended on its budget of steps (its
        steps and their interpolants are those of a finished call; CyRK's ``call`` only asks
        ``success``), or on a failed or stopped step (then only up to the step before it)."""
        ctypes.c_bool.from_address(result + _SUCCESS_AT).value = True

    def _solver(self, result: int) -> int:
        solver = ctypes.c_void_p.from_address(result + _SOLVER_AT).value
        if not solver:
            raise RuntimeError("CyRK's result has no solver (it was not kept)")
        return solver

    def check_layout(self) -> None:
        """Raise ``UsageError`` unless this CyRK is laid out as ``next_step_size`` and
        ``allow_dense_output`` use it: y' = 0 from a known first step (no error, so each
        step grows by scipy's and CyRK's largest factor), on a budget of one step and to its
        end, read through the offsets, must agree with the C API's own getters."""
        derivative = ctypes.CFUNCTYPE(None, _DOUBLES, _DOUBLE, _DOUBLES, _POINTER, _POINTER)(
            lambda dy, t, y, args, pre_eval: dy.__setitem__(0, 0.0))
        y0, tolerance, no_args = (ctypes.c_double * 1)(1.0), (ctypes.c_double * 1)(1e-6), (ctypes.c_char * 8)()
        dense = (ctypes.c_double * 1)()
        found = []
        for t_end, budget in ((1e6, 1), (1.0, 0)):
            result = self.solve(ctypes.cast(derivative, _POINTER).value, 0.0, t_end, ctypes.addressof(y0), 1,
                                METHOD_NUMBERS["RK45"], 0, 0, ctypes.addressof(no_args), 8, budget, 1,
                                True, None, 0, None, None, 0, ctypes.addressof(tolerance), 1,
                                ctypes.addressof(tolerance), 1, float("inf"), _PROBE_FIRST_STEP, True)
            if not result:
                raise MemoryError("CyRK could not allocate its solver")
            try:
                solver = self._solver(result)
                success = ctypes.c_bool.from_address(result + _SUCCESS_AT).value
                found.append((ctypes.c_double.from_address(solver + _T_NOW_AT).value == self.t_now(result),
                              ctypes.c_void_p.from_address(solver + _Y_NOW_AT).value
                              == ctypes.cast(self.y_now(result), _POINTER).value,
                              success == self.success(result) == (budget == 0)))
                if budget:
                    found.append((self.t_now(result), self.next_step_size(result)))
                    self.allow_dense_output(result)
                    found.append(self.call_vectorized(result, ctypes.addressof(_PROBE_T), 1, ctypes.addressof(dense)))
            finally:
                self.free(result)
        expected = [(True, True, True), (_PROBE_FIRST_STEP, _PROBE_FIRST_STEP * _PROBE_GROWTH), self.NO_ERROR,
                    (True, True, True)]
        if found != expected or dense[0] != 1.0:
            raise UsageError("backend 'cyrk': the installed CyRK is not laid out as driftlab reads it (one step of "
                             f"y' = 0 gave {found}, expected {expected}); use --backend scipy")

    def message(self, status: int) -> str:
        """CyRK's words for a status code."""
        text = ctypes.create_string_buffer(256)
        self.status_message(status, text, len(text))
        return text.value.decode(errors="replace")


@cache
def api() -> _Api:
    """CyRK's C API, loaded once per process."""
    spec = module_spec("CyRK")  # found, not imported
    libraries = sorted(Path(spec.submodule_search_locations[0], "nb").glob("numba_c_api*.so")) if spec else []
    if not libraries:
        raise UsageError("backend 'cyrk' needs CyRK's C API (CyRK/nb/numba_c_api); pip install 'driftlab[fast]'")
    check_cpu(Path(spec.submodule_search_locations[0]))
    loaded = _Api(ctypes.CDLL(str(libraries[0])))
    loaded.check_layout()
    return loaded


def check_cpu(package: Path) -> None:
    """Run CyRK's ``_cpu_check.check_cpu`` (a module of its own, loaded from its file: CyRK's
    package would import numba) and raise its ``ImportError`` as a one-line ``UsageError``."""
    spec = importlib.util.spec_from_file_location("driftlab_cyrk_cpu_check", package / "_cpu_check.py")
    if spec is None or not (package / "_cpu_check.py").exists():
        return  # a CyRK without the check
    check = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(check)
    try:
        check.check_cpu()
    except ImportError as error:
        first_paragraph = " ".join(str(error).split("\n\n")[0].split())
        raise UsageError(f"backend 'cyrk': {first_paragraph} (use --backend scipy)") from None


__all__ = ["BUDGET_SPENT", "METHOD_NUMBERS", "api", "check_cpu"]
