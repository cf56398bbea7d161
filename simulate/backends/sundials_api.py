"""SUNDIALS IDA's C API through ctypes, from the libraries scikit-sundae ships, for a
residual that is itself a C function (``simulate.kernels.templates.dae_residual_callback``).

scikit-sundae calls its residual as a Python function, wrapping IDA's three vectors in
numpy arrays on every call: some 10 us a call, most of a compiled residual's run. Here IDA
calls the compiled residual directly. It is set up call for call as scikit-sundae's
``IDA(resfn, rtol=, atol=array, algebraic_idx=, max_num_steps=)`` sets it up (its dense
linear solver, its defaults for every other option), so it takes the same steps bit for bit
(tests/test_ida_numba.py). These are scikit-sundae's bundled libraries: the one module that
knows their names; ``api()`` raises ``Unavailable`` where they are not found as expected
(then the backend runs through scikit-sundae's Python interface).
"""

from __future__ import annotations

import ctypes
from functools import cache
from pathlib import Path

import numpy as np

_POINTER, _INT, _DOUBLE, _LONG = ctypes.c_void_p, ctypes.c_int, ctypes.c_double, ctypes.c_long
# scikit-sundae's IDA defaults (sksundae/_cy_ida.pyx), which the ida backend leaves as they are
_DEFAULTS = {"IDASetMaxNonlinIters": (_INT, 4), "IDASetMaxConvFails": (_INT, 10)}
_STEP_DEFAULTS = {"IDASetInitStep": 0.0, "IDASetMinStep": 0.0, "IDASetMaxStep": 0.0}
MAX_ORDER = 5
# name -> (library, result type, argument types); sunindextype is int in scikit-sundae's build
_FUNCTIONS = {
    "SUNContext_Create": ("core", _INT, [_INT, _POINTER]),
    "SUNContext_Free": ("core", _INT, [_POINTER]),
    "SUNContext_ClearErrHandlers": ("core", _INT, [_POINTER]),
    "SUNMatDestroy": ("core", None, [_POINTER]),
    "SUNLinSolFree": ("core", _INT, [_POINTER]),
    "N_VNew_Serial": ("nvecserial", _POINTER, [_INT, _POINTER]),
    "N_VDestroy": ("core", None, [_POINTER]),
    "N_VGetArrayPointer": ("core", ctypes.POINTER(_DOUBLE), [_POINTER]),
    "SUNDenseMatrix": ("sunmatrixdense", _POINTER, [_INT, _INT, _POINTER]),
    "SUNLinSol_Dense": ("sunlinsoldense", _POINTER, [_POINTER, _POINTER, _POINTER]),
    "IDACreate": ("ida", _POINTER, [_POINTER]),
    "IDASetUserData": ("ida", _INT, [_POINTER, _POINTER]),
    "IDAInit": ("ida", _INT, [_POINTER, _POINTER, _DOUBLE, _POINTER, _POINTER]),
    "IDASVtolerances": ("ida", _INT, [_POINTER, _DOUBLE, _POINTER]),
    "IDASetLinearSolver": ("ida", _INT, [_POINTER, _POINTER, _POINTER]),
    "IDASetMaxNonlinIters": ("ida", _INT, [_POINTER, _INT]),
    "IDASetMaxConvFails": ("ida", _INT, [_POINTER, _INT]),
    "IDASetId": ("ida", _INT, [_POINTER, _POINTER]),
    "IDASetInitStep": ("ida", _INT, [_POINTER, _DOUBLE]),
    "IDASetMinStep": ("ida", _INT, [_POINTER, _DOUBLE]),
    "IDASetMaxStep": ("ida", _INT, [_POINTER, _DOUBLE]),
    "IDASetMaxOrd": ("ida", _INT, [_POINTER, _INT]),
    "IDASetMaxNumSteps": ("ida", _INT, [_POINTER, _LONG]),
    "IDASetStopTime": ("ida", _INT, [_POINTER, _DOUBLE]),
    "IDASolve": ("ida", _INT, [_POINTER, _DOUBLE, _POINTER, _POINTER, _POINTER, _INT]),
    "IDAGetNumJacEvals": ("ida", _INT, [_POINTER, _POINTER]),
    "IDAFree": ("ida", None, [_POINTER]),
}


class Unavailable(Exception):
    """scikit-sundae's SUNDIALS libraries are not where, or not as, this module expects them."""


class _Api:
    def __init__(self, libraries: dict[str, ctypes.CDLL]):
        for name, (library, result, arguments) in _FUNCTIONS.items():
            try:
                function = getattr(libraries[library], name)
            except AttributeError:
                raise Unavailable(f"no {name} in scikit-sundae's SUNDIALS") from None
            function.restype, function.argtypes = result, arguments
            setattr(self, name, function)


@cache
def api() -> _Api:
    """The C API, loaded once per process from scikit-sundae's libraries (the very ones its
    extension has loaded), its serial vectors checked to be laid out as the compiled residual
    reads them."""
    import sksundae._cy_ida  # noqa: F401 -- loads the libraries (and checks the package is whole)

    folder = Path(sksundae._cy_ida.__file__).resolve().parents[1] / "scikit_sundae.libs"
    libraries = {}
    for name in ("core", "nvecserial", "sunmatrixdense", "sunlinsoldense", "ida"):
        found = sorted(folder.glob(f"libsundials_{name}-*.so*"))
        if len(found) != 1:
            raise Unavailable(f"no single libsundials_{name} in {folder}")
        libraries[name] = ctypes.CDLL(str(found[0]))
    loaded = _Api(libraries)
    _check_layout(loaded)
    return loaded


def _check_layout(c: _Api) -> None:
    from simulate.kernels.templates import SERIAL_DATA_AT

    context = ctypes.c_void_p()
    if c.SUNContext_Create(0, ctypes.byref(context)) < 0:
        raise Unavailable("SUNContext_Create failed")
    vector = c.N_VNew_Serial(3, context)
    try:
        content = ctypes.c_void_p.from_address(vector).value
        data = ctypes.c_void_p.from_address(content + SERIAL_DATA_AT).value
        if data != ctypes.cast(c.N_VGetArrayPointer(vector), ctypes.c_void_p).value:
            raise Unavailable("a serial N_Vector is not laid out as the compiled residual reads it")
    finally:
        c.N_VDestroy(vector)
        c.SUNContext_Free(ctypes.byref(context))


class Solver:
    """One IDA integration of a C residual: the set-up of scikit-sundae's ``IDA`` and its
    ``init_step`` (no initial-condition correction), then ``step`` in IDA's one-step mode."""

    def __init__(self, residual: int, user_data: np.ndarray, Y0: np.ndarray, Yp0: np.ndarray, rtol: float,
                 atol: np.ndarray, algebraic: list[int], max_num_steps: int, tstop: float):
        self.c = c = api()
        self.user_data = user_data  # kept alive: IDA holds its address
        size = len(Y0)
        self.context = ctypes.c_void_p()
        self.mem = ctypes.c_void_p()
        self.vectors = []
        self.matrix = self.solver = None
        self._check(c.SUNContext_Create(0, ctypes.byref(self.context)), "SUNContext_Create")
        self.yy, self.yp = self._vector(Y0), self._vector(Yp0)
        self.matrix = c.SUNDenseMatrix(size, size, self.context)
        self.solver = c.SUNLinSol_Dense(self.yy, self.matrix, self.context)
        self.mem.value = c.IDACreate(self.context)
        if not (self.matrix and self.solver and self.mem.value):
            self.free()
            raise MemoryError("SUNDIALS could not allocate IDA")
        mem = self.mem
        try:
            self._check(c.IDASetUserData(mem, user_data.ctypes.data), "IDASetUserData")
            self._check(c.IDAInit(mem, residual, 0.0, self.yy, self.yp), "IDAInit")
            self._check(c.IDASVtolerances(mem, rtol, self._vector(atol)), "IDAtolerances")
            self._check(c.IDASetLinearSolver(mem, self.solver, self.matrix), "IDASetLinearSolver")
            for name, (kind, value) in _DEFAULTS.items():
                self._check(getattr(c, name)(mem, value), name)
            c.SUNContext_ClearErrHandlers(self.context)  # scikit-sundae prints errors; a failed run reports its own
            ids = np.ones(size)
            ids[algebraic] = 0.0
            self._check(c.IDASetId(mem, self._vector(ids)), "IDASetId")
            for name, value in _STEP_DEFAULTS.items():
                self._check(getattr(c, name)(mem, value), name)
            self._check(c.IDASetMaxOrd(mem, MAX_ORDER), "IDASetMaxOrd")
            self._check(c.IDASetMaxNumSteps(mem, max_num_steps), "IDASetMaxNumSteps")
            self._check(c.IDASetStopTime(mem, tstop), "IDASetStopTime")
        except BaseException:
            self.free()
            raise
        self.tstop = tstop
        self.t = np.zeros(1)  # where IDASolve puts the t it reached
        self.y = np.ctypeslib.as_array(c.N_VGetArrayPointer(self.yy), (size,))  # IDA's own, updated in place
        self._solve = ctypes.cast(c.IDASolve, ctypes.c_void_p).value

    def _vector(self, values: np.ndarray) -> int:
        vector = self.c.N_VNew_Serial(len(values), self.context)
        if not vector:
            raise MemoryError("SUNDIALS could not allocate a vector")
        self.vectors.append(vector)
        np.ctypeslib.as_array(self.c.N_VGetArrayPointer(vector), (len(values),))[:] = values
        return vector

    @staticmethod
    def _check(flag: int, name: str) -> None:
        if flag < 0:  # in scikit-sundae's words (its set-up raises these)
            raise RuntimeError(f"{name} - {message(flag, linear_solver=name == 'IDASetLinearSolver')}")

    def steps(self, times: np.ndarray, states: np.ndarray) -> tuple[int, int, int]:
        """Up to ``len(times)`` internal steps towards ``tstop`` in a compiled loop
        (``simulate.kernels.templates.ida_steps``: its result); ``self.t`` and ``self.y``
        are where the last one got."""
        from simulate.kernels.templates import ida_steps

        return ida_steps(self._solve, self.mem.value, self.tstop, self.t.ctypes.data, self.yy, self.yp, self.t,
                         self.y, self.user_data, times, states)

    def jacobian_evaluations(self) -> int:
        count = ctypes.c_long()
        self.c.IDAGetNumJacEvals(self.mem, ctypes.byref(count))
        return count.value

    def free(self) -> None:
        c = self.c
        if self.mem.value:
            c.IDAFree(ctypes.byref(self.mem))
        if self.solver:
            c.SUNLinSolFree(self.solver)
        if self.matrix:
            c.SUNMatDestroy(self.matrix)
        for vector in self.vectors:
            c.N_VDestroy(vector)
        self.vectors, self.solver, self.matrix = [], None, None
        if self.context.value:
            c.SUNContext_Free(ctypes.byref(self.context))


def message(flag: int, linear_solver: bool = False) -> str:
    """IDA's words for ``flag`` (``linear_solver``: its linear solver's), scikit-sundae's (the
    ida backend's failures quote them)."""
    from sksundae._cy_ida import IDAMESSAGES, LSMESSAGES

    messages = LSMESSAGES if linear_solver else IDAMESSAGES
    return messages.get(flag, f"an unrecognized error ({flag})")


__all__ = ["Solver", "Unavailable", "api", "message"]
