"""A formulation's right-hand side compiled with numba, from the model's own functions.

Nothing here knows a particular model: ``compiled(fn)`` compiles any model function (the
contract keeps them plain functions of floats and arrays, ``p`` last), and
``rhs_address`` composes them into the right-hand side of ``acceleration``, ``baumgarte``
or ``velocity-naive`` (its ``on_singular = lstsq``: with ``stop`` the run ends before the
first step) as a C callback of the signature CyRK's C++ solvers call,
``void(double* dy, double t, double* y, double* args)``.

Everything is compiled with ``cache=True`` (into ``__pycache__`` beside the source), so
only the first process pays for the compilation. The callback is a template below
(``_rhs``, which calls ``SOLUTION``: ``_augmented_solution`` or
``_velocity_naive_solution``), copied once per (model, formulation) with the model's
functions and sizes as its globals and a name of its own, which names its cache file.
``sample_rows_function`` compiles ``_sample_rows`` the same way: a block of samples'
recorded columns (reactions, residuals, extras) in one call; ``dae_residual_function``
compiles ``_dae_residual``, the residual that IDA solves for ``ggl`` and ``velocity``
(``backends.ida_numba``; an ``njit`` function called from Python, as scikit-sundae calls
its residual with numpy arrays, not a C callback); ``dae_residual_callback`` compiles the same
residual as the C callback SUNDIALS' IDA calls itself, and ``ida_steps`` is the loop of IDA's
steps that calls it (``backends.ida_numba``'s runs that record every step). Globals, not a
closure: numba keys a closure's cache on its cells, and a dispatcher's pickle holds an id
that is new in every process, so such a cache would never be hit. The name carries a hash
of the model's source, since numba checks only the template's own file for staleness.

``args`` and the control block are ``simulate.kernels.abi``'s, as for ``simulate.kernels.llvm``,
which compiles ``acceleration`` and ``baumgarte`` without numba where it can.
"""

from __future__ import annotations

import hashlib
import inspect
import types
from collections.abc import Callable
from pathlib import Path

import numpy as np
from llvmlite import ir
from numba import carray, cfunc, njit
from numba.extending import intrinsic, overload
from numba.types import CPointer, float64, int32, int64, void, voidptr

from simulate.formulations import elimination
from simulate.formulations.base import Kernels
from simulate.kernels.abi import control_block, kernel_args, kernels_of
from simulate.models.base import Model

SIGNATURE = void(CPointer(float64), float64, CPointer(float64), CPointer(float64))

# the model's functions the templates call (phi first: a non-holonomic model has none)
MODEL_FUNCTIONS = ("phi", "mass_matrix", "forces", "constraint_matrix", "gamma", "physical_reactions",
                   "residual_values", "extra_values")

_compiled: dict = {}  # one dispatcher per Python function: numba compiles each once per process
_kernels: dict = {}  # (model, kernels' name) -> the cfunc, kept alive: CyRK only holds its address
_row_kernels: dict = {}  # (model, kernels' name) -> the compiled _sample_rows
_residual_kernels: dict = {}  # (model, formulation) -> the compiled _dae_residual
_residual_callbacks: dict = {}  # (model, formulation) -> the cfunc of _dae_residual_callback
# IDA's residual as SUNDIALS calls it: int(sunrealtype t, N_Vector yy, N_Vector yp, N_Vector rr, void* user_data)
RESIDUAL_SIGNATURE = int32(float64, voidptr, voidptr, voidptr, voidptr)
# where a serial N_Vector's data pointer is, in bytes into its content (SUNDIALS 7: after
# sunindextype length and sunbooleantype own_data, both int); backends.sundials_api checks it
SERIAL_DATA_AT = 8
RESIDUAL_BLOCK = 3  # the callback's user data: [calls, 1.0 once the residual was not finite, its t], then p


def compiled(fn):
    """``fn`` compiled with numba. The plain functions of the same module it calls (the
    vehicle's ``driver``) are compiled too and put in its globals in their place; the
    model's module itself is left as it is."""
    if fn in _compiled:
        return _compiled[fn]
    namespace = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        helper = namespace.get(name)
        if inspect.isfunction(helper) and helper.__module__ == fn.__module__:
            namespace[name] = compiled(helper)
    copy = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__, fn.__closure__)
    copy.__qualname__, copy.__module__ = fn.__qualname__, fn.__module__
    _compiled[fn] = njit(cache=True)(copy)
    return _compiled[fn]


@overload(elimination.swap_rows, inline="always")
def _swap_rows(A, i, j):
    """``elimination.swap_rows`` for numba's 2-D arrays: entry by entry."""
    def swap(A, i, j):
        for column in range(A.shape[1]):
            A[i, column], A[j, column] = A[j, column], A[i, column]
    return swap


solve_in_place = njit(cache=True)(elimination.solve_in_place)  # the Python formulations' own, compiled


def rhs_address(model: Model, formulation: str) -> int:
    """The address of the compiled ``dy/dt`` of ``formulation`` on ``model``."""
    kernels = kernels_of(formulation)
    key = (model.name, kernels.name)
    if key not in _kernels:
        _kernels[key] = instantiate(_rhs, model_namespace(model, kernels), model, kernels.name,
                                    lambda **options: cfunc(SIGNATURE, **options))
    return _kernels[key].address


@intrinsic
def _block_at(typingctx, bits):
    """The ``double*`` whose address the double ``bits`` holds bit for bit."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(builder.bitcast(args[0], ir.IntType(64)), context.get_value_type(CPointer(float64)))
    return CPointer(float64)(float64), codegen


@njit(cache=True)
def go_on(t, bits) -> bool:
    """One evaluation at ``t``, noted in the control block at ``bits``: False once a stop is set."""
    control = carray(_block_at(bits), (3,))
    if control[0] != 0.0:
        return False
    control[1], control[2] = t, control[2] + 1.0
    return True


def sample_rows_function(model: Model, formulation):
    """``rows(t, Y)``: the recorded columns (``model.fields``) of the samples ``t``, ``Y``
    of a run of ``formulation`` (an object), computed compiled over the whole block."""
    kernels = formulation.kernels
    name = kernels.name
    if (model.name, name) not in _row_kernels:
        # nogil: the run computes a block's rows on a thread while it records the last block's
        _row_kernels[model.name, name] = instantiate(_sample_rows, model_namespace(model, kernels), model, name,
                                                     lambda **options: njit(nogil=True, **options))
    kernel, args, width = _row_kernels[model.name, name], kernel_args(formulation, control_block()), len(model.fields)

    def rows(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
        out = np.empty((len(t), width))
        kernel(np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(Y, dtype=np.float64), args, out)
        return out
    return rows


def dae_residual_function(formulation) -> Callable[[float, np.ndarray, np.ndarray, np.ndarray], bool]:
    """``residual(t, Y, Yp, res)``: ``formulation.residual`` (a ``ggl`` or ``velocity``
    object) compiled, filling ``res`` in place as IDA calls it; True if every entry is
    finite, so that the caller needs no ``np.isfinite`` of its own."""
    model = formulation.model
    key = (model.name, formulation.name)
    if key not in _residual_kernels:
        namespace = model_namespace(model, formulation.kernels) | {
            "STABILIZED": formulation.kernels.residual == "stabilized"}
        _residual_kernels[key] = instantiate(_dae_residual, namespace, model, formulation.name, njit)
    kernel, p = _residual_kernels[key], np.array(formulation.p, dtype=np.float64)

    def residual(t: float, Y: np.ndarray, Yp: np.ndarray, res: np.ndarray) -> bool:
        return kernel(t, Y, Yp, res, p)
    return residual


def dae_residual_callback(formulation) -> tuple[int, np.ndarray]:
    """The address of ``_dae_residual_callback`` compiled for ``formulation`` (a ``ggl`` or
    ``velocity`` object), a C function SUNDIALS' IDA calls itself, and its user data: a
    block of ``RESIDUAL_BLOCK`` doubles (residual calls, whether one was not finite and
    where) followed by the parameters. The residual is ``dae_residual_function``'s kernel."""
    model = formulation.model
    key = (model.name, formulation.name)
    if key not in _residual_callbacks:
        namespace = model_namespace(model, formulation.kernels) | {
            "STABILIZED": formulation.kernels.residual == "stabilized"}
        residual = instantiate(_dae_residual, namespace, model, formulation.name, njit)
        namespace |= {"RESIDUAL": residual, "SIZE": formulation.size}
        _residual_callbacks[key] = instantiate(_dae_residual_callback, namespace, model, formulation.name,
                                               lambda **options: cfunc(RESIDUAL_SIGNATURE, **options))
    block = np.concatenate((np.zeros(RESIDUAL_BLOCK), np.asarray(formulation.p, dtype=np.float64)))
    return _residual_callbacks[key].address, block


@intrinsic
def _serial_data(typingctx, vector):
    """The ``double*`` data of the serial N_Vector ``vector`` (its content's ``data``)."""
    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        content = builder.load(builder.bitcast(args[0], pointer.as_pointer()))  # N_Vector -> content
        data_at = builder.gep(content, [ir.Constant(ir.IntType(64), SERIAL_DATA_AT)])
        data_type = context.get_value_type(CPointer(float64))
        return builder.load(builder.bitcast(data_at, data_type.as_pointer()))
    return CPointer(float64)(voidptr), codegen


@intrinsic
def _doubles_at(typingctx, address):
    """The ``void*`` ``address`` as a ``double*``."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(CPointer(float64)))
    return CPointer(float64)(voidptr), codegen


# why ida_steps returned
STEPS_GO_ON, STEPS_DONE, STEPS_IDA_FAILED, STEPS_RESIDUAL_NOT_FINITE, STEPS_STATE_NOT_FINITE = range(5)
_IDA_ONE_STEP, _IDA_TSTOP_RETURN = 2, 1


@intrinsic
def _ida_solve(typingctx, function, mem, tout, tret, yy, yp):
    """``IDASolve(mem, tout, tret, yy, yp, IDA_ONE_STEP)`` through its address ``function``
    (addresses as integers: a function pointer known only at run time keeps the loop cacheable)."""
    def codegen(context, builder, signature, args):
        byte, double = ir.IntType(8).as_pointer(), ir.DoubleType()
        function_type = ir.FunctionType(ir.IntType(32), [byte, double, double.as_pointer(), byte, byte,
                                                         ir.IntType(32)])
        solve = builder.inttoptr(args[0], function_type.as_pointer())
        pointers = [builder.inttoptr(args[i], kind) for i, kind in ((1, byte), (3, double.as_pointer()), (4, byte),
                                                                    (5, byte))]
        return builder.call(solve, [pointers[0], args[2], *pointers[1:], ir.Constant(ir.IntType(32), _IDA_ONE_STEP)])
    return int32(int64, int64, float64, int64, int64, int64), codegen


@njit(cache=True, nogil=True)  # nogil: the run computes the last block's rows on a thread meanwhile
def ida_steps(solve, mem, tstop, tret_address, yy, yp, tret, Y, block, times, states):  # pragma: no cover
    """Up to ``len(times)`` internal steps of IDA (``solve``: IDASolve's address; ``mem``,
    ``yy``, ``yp``: its memory and vectors; ``Y``: ``yy``'s data; ``tret``: the double at
    ``tret_address``; ``block``: the residual callback's user data), each step's t and the
    first ``states.shape[1]`` entries of Y into ``times`` and ``states``, as ``Ida.solve``
    checks them one by one. Returns (steps recorded, IDA's last flag, why it returned:
    STEPS_*); a step that failed, or whose Y is not finite, is not recorded."""
    for i in range(times.shape[0]):
        flag = _ida_solve(solve, mem, tstop, tret_address, yy, yp)
        if block[1] != 0.0:
            return i, flag, STEPS_RESIDUAL_NOT_FINITE
        for j in range(Y.shape[0]):
            if not np.isfinite(Y[j]):
                return i, flag, STEPS_STATE_NOT_FINITE
        if flag < 0:
            return i, flag, STEPS_IDA_FAILED
        times[i] = tret[0]
        for j in range(states.shape[1]):
            states[i, j] = Y[j]
        if flag == _IDA_TSTOP_RETURN or tret[0] >= tstop:
            return i + 1, flag, STEPS_DONE
    return times.shape[0], 0, STEPS_GO_ON


def model_namespace(model: Model, kernels: Kernels, base: dict | None = None) -> dict:
    """The globals of the templates' copies for ``model`` and a formulation's ``kernels``
    (``base``: another template module's globals, by default this one's): sizes, switches,
    the compiled model functions and SOLUTION, the formulation's system."""
    n_p, n = len(model.parameters), len(model.coordinates)
    least_squares = kernels.system == "least-squares"
    namespace = (globals() if base is None else base) | {
        "N": n, "K": len(model.reactions), "N_P": n_p,
        "N_ARGS": n_p + len(kernels.options) + 1,
        "FEEDBACK": kernels.feedback, "HOLONOMIC": model.phi is not None,
        "SOLVES_DQ": least_squares, "MULTIPLIERS": 2 * n if least_squares else n,
        "phi": compiled(model.phi) if model.phi is not None else _no_phi, "solve_in_place": solve_in_place,
    }
    for name in MODEL_FUNCTIONS[1:]:
        namespace[name] = compiled(getattr(model, name))
    solution = _velocity_naive_solution if least_squares else _augmented_solution
    namespace["SOLUTION"] = instantiate(solution, namespace, model, kernels.name, njit)
    return namespace


def instantiate(template, namespace: dict, model: Model, name: str, compile_with):
    """``template`` with ``namespace`` as its globals, compiled (cached) under a name of
    its own: the model, ``name`` (the formulation's code), the template and a hash of the
    model's source (every file its functions come from: a model may take some from elsewhere).
    The one template mechanism of the numba kernels (here, simulate.kernels.projection,
    simulate.kernels.steps)."""
    functions = [getattr(model, name) for name in MODEL_FUNCTIONS if getattr(model, name) is not None]
    files = sorted({inspect.getsourcefile(fn) for fn in functions})
    tag = hashlib.sha256(b"\0".join(Path(file).read_bytes() for file in files)).hexdigest()[:16]
    copy = types.FunctionType(template.__code__, namespace, template.__name__)
    copy.__qualname__ = f"{model.name}_{name}{template.__name__}_{tag}".replace("-", "_")
    return compile_with(cache=True)(copy)


@njit(cache=True)
def _no_phi(q, p):  # stands in for a non-holonomic model's phi, which HOLONOMIC keeps uncalled
    return np.zeros(0)


# N, K, N_P, N_ARGS, FEEDBACK, HOLONOMIC, SOLVES_DQ, MULTIPLIERS, STABILIZED, SOLUTION and the model
# functions are the globals model_namespace gives each copy; numba takes globals as
# compile-time constants.
# Explicit loops, not slice assignments: numba takes seconds to compile a 2-d slice
# assignment and a fraction of one for the loops, which run no slower.
def _augmented_solution(t, q, v, args):  # pragma: no cover (runs compiled)
    """``[dv/dt, lam]`` from ``[M -G^T; G 0] [dv/dt; lam] = [f; c]``, with ``c`` the
    constraint rows' right-hand side (gamma, and baumgarte's feedback); NaN where the
    system is singular."""
    p = args[:N_P]  # noqa: F821
    M, f, G, c = mass_matrix(q, p), forces(t, q, v, p), constraint_matrix(t, q, p), gamma(t, q, v, p)  # noqa: F821
    if FEEDBACK:  # noqa: F821 -- baumgarte: gamma - 2 zeta omega (G v) - omega^2 phi, as formulations.baumgarte
        omega, zeta = args[N_P], args[N_P + 1]  # noqa: F821
        for i in range(K):  # noqa: F821
            for j in range(N):  # noqa: F821
                c[i] -= 2.0 * zeta * omega * G[i, j] * v[j]
        if HOLONOMIC:  # noqa: F821
            position = phi(q, p)  # noqa: F821 -- the holonomic rows, first in G
            for i in range(position.shape[0]):
                c[i] -= omega * omega * position[i]
    A = np.zeros((N + K, N + K))  # noqa: F821
    b = np.empty(N + K)  # noqa: F821
    for i in range(N):  # noqa: F821
        for j in range(N):  # noqa: F821
            A[i, j] = M[i, j]
        b[i] = f[i]
    for i in range(K):  # noqa: F821
        for j in range(N):  # noqa: F821
            A[N + i, j] = G[i, j]  # noqa: F821
            A[j, N + i] = -G[i, j]  # noqa: F821
        b[N + i] = c[i]  # noqa: F821
    if not solve_in_place(A, b):
        b[:] = np.nan  # a singular system: the solver sees a non-finite derivative and stops
    return b


def _velocity_naive_solution(t, q, v, args):  # pragma: no cover (runs compiled)
    """formulations.velocity_naive's singular system in ``[dq/dt, dv/dt, lam]``, solved by
    least squares as numpy's ``lstsq`` solves it there (LAPACK's gelsd, the same cut-off
    for singular values)."""
    p = args[:N_P]  # noqa: F821
    M, f, G = mass_matrix(q, p), forces(t, q, v, p), constraint_matrix(t, q, p)  # noqa: F821
    size = 2 * N + K  # [I 0 0; 0 M -G^T; G 0 0] [dq/dt; dv/dt; lam] = [v; f; 0]  # noqa: F821
    A, b = np.zeros((size, size)), np.zeros(size)
    for i in range(N):  # noqa: F821
        A[i, i] = 1.0
        b[i], b[N + i] = v[i], f[i]  # noqa: F821
        for j in range(N):  # noqa: F821
            A[N + i, N + j] = M[i, j]  # noqa: F821
    for i in range(K):  # noqa: F821
        for j in range(N):  # noqa: F821
            A[N + j, 2 * N + i] = -G[i, j]  # noqa: F821
            A[2 * N + i, j] = G[i, j]  # noqa: F821
    return np.linalg.lstsq(A, b, np.finfo(np.float64).eps * size)[0]  # numpy's rcond=None


def _rhs(dy_ptr, t, y_ptr, args_ptr):  # pragma: no cover (runs compiled)
    """dy/dt from SOLUTION: ``[v, dv/dt]``, or, where the solution has ``dq/dt`` too
    (velocity-naive's least squares), ``[dq/dt, dv/dt]`` as it found them."""
    y, dy, args = carray(y_ptr, (2 * N,)), carray(dy_ptr, (2 * N,)), carray(args_ptr, (N_ARGS,))  # noqa: F821
    if not go_on(t, args[N_ARGS - 1]):  # noqa: F821
        dy[:] = np.nan
        return
    q, v = y[:N], y[N:]  # noqa: F821
    x = SOLUTION(t, q, v, args)  # noqa: F821
    for i in range(N):  # noqa: F821
        dy[i] = x[i] if SOLVES_DQ else v[i]  # noqa: F821
        dy[N + i] = x[MULTIPLIERS - N + i]  # noqa: F821


def _dae_residual(t, Y, Yp, res, p):  # pragma: no cover (runs compiled)
    """``F(t, Y, dY/dt)`` of ``velocity`` or, STABILIZED, of ``ggl`` into ``res``, the
    rows of ``DaeFormulation.newton_residual`` and the formulation's ``residual`` in their
    order: ``dq/dt - v (- G^T mu)``, ``M dv/dt - f - G^T lam``, ``G v`` and for ggl ``phi``
    (the holonomic rows, first in G), then ``mu = 0`` for the rows that have no phi.
    True if every entry is finite."""
    q, v = Y[:N], Y[N:2 * N]  # noqa: F821
    M, f, G = mass_matrix(q, p), forces(t, q, v, p), constraint_matrix(t, q, p)  # noqa: F821
    for i in range(N):  # noqa: F821
        res[i] = Yp[i] - v[i]
        inertia, reaction = 0.0, 0.0
        for j in range(N):  # noqa: F821
            inertia += M[i, j] * Yp[N + j]  # noqa: F821
        for j in range(K):  # noqa: F821
            reaction += G[j, i] * Y[2 * N + j]  # noqa: F821
        res[N + i] = inertia - f[i] - reaction  # noqa: F821
    for i in range(K):  # noqa: F821
        total = 0.0
        for j in range(N):  # noqa: F821
            total += G[i, j] * v[j]
        res[2 * N + i] = total  # noqa: F821
    if STABILIZED:  # noqa: F821
        mu = 2 * N + K  # noqa: F821 -- where mu starts in Y, and its rows in res
        for i in range(N):  # noqa: F821
            correction = 0.0
            for j in range(K):  # noqa: F821
                correction += G[j, i] * Y[mu + j]
            res[i] -= correction
        position = phi(q, p)  # noqa: F821
        for i in range(K):  # noqa: F821
            res[mu + i] = position[i] if i < position.shape[0] else Y[mu + i]
    finite = True
    for i in range(res.shape[0]):
        finite = finite and np.isfinite(res[i])
    return finite


def _dae_residual_callback(t, yy, yp, rr, data):  # pragma: no cover (runs compiled)
    """RESIDUAL (``_dae_residual``) as IDA calls it, counting its calls in the user data
    block; a residual that is not finite is noted there with its t and ends the run (-1:
    unrecoverable, as scikit-sundae returns when its Python residual raises)."""
    block = carray(_doubles_at(data), (RESIDUAL_BLOCK + N_P,))  # noqa: F821
    block[0] += 1.0
    Y, Yp = carray(_serial_data(yy), (SIZE,)), carray(_serial_data(yp), (SIZE,))  # noqa: F821
    res = carray(_serial_data(rr), (SIZE,))  # noqa: F821
    if RESIDUAL(t, Y, Yp, res, block[RESIDUAL_BLOCK:]):  # noqa: F821
        return 0
    block[1], block[2] = 1.0, t
    return -1


def _sample_rows(t, Y, args, rows):  # pragma: no cover (runs compiled)
    """The recorded columns of every sample (``t``, ``Y`` their times and states) into
    ``rows``: t, the state, the reactions from SOLUTION's multipliers, residuals, extras."""
    p = args[:N_P]  # noqa: F821
    for s in range(t.shape[0]):
        q, v = Y[s, :N], Y[s, N:]  # noqa: F821
        lam = SOLUTION(t[s], q, v, args)[MULTIPLIERS:MULTIPLIERS + K]  # noqa: F821
        reactions = physical_reactions(t[s], q, v, lam, p)  # noqa: F821
        residuals, extras = residual_values(t[s], q, v, p), extra_values(t[s], q, v, p)  # noqa: F821
        rows[s, 0] = t[s]
        column = 1
        for values in (Y[s], reactions, residuals, extras):
            for value in values:
                rows[s, column] = value
                column += 1


__all__ = ["SIGNATURE", "compiled", "instantiate", "model_namespace", "rhs_address", "kernel_args", "control_block",
           "solve_in_place", "sample_rows_function", "dae_residual_function",
           "dae_residual_callback", "ida_steps", "RESIDUAL_BLOCK", "SERIAL_DATA_AT"]
