"""``acceleration``'s and ``baumgarte``'s right-hand side and recorded rows, written as
LLVM IR from the model's generated functions and compiled by llvmlite: no numba.

Why not numba, which compiles the rest (``simulate.kernels.templates``): loading even a cached
numba function first sets up numba's whole compiler (its typing and lowering registries),
0.5 to 1 s of every process, more than a default run takes on scipy. llvmlite alone loads
in 0.1 s, and its machine code is cached here, so a cached run pays only that.

The model functions the builder generates are straight-line Python on floats: reads of
``_q[i]``, ``_v[i]``, ``_lam[i]``, ``_p[i]`` and ``t``, assignments, arithmetic, ``math``
functions, ``abs``, conditional expressions, and one ``numpy.array((...))`` returned. Each
is translated from its source (``_Translation``) into IR that does the same floating-point
operations in the same order, calling the same libm (constants are folded in Python, as
Python folds them); the system and its elimination are emitted as
``formulations.elimination.solve_in_place`` does them. So the compiled right-hand side equals the
Python one bit for bit (tests/test_compiled.py), as numba's does. A function with anything
else (a call of a helper, say) raises ``Untranslatable``, and the backend compiles that
model with numba instead.

The IR's machine code is cached under the driftlab cache folder (``models.loader``),
named by a hash of the IR and the CPU: a new model, a changed one or another machine
compiles afresh. The IR's text is cached there too, named by a hash of what the
translation reads, since translating costs more than loading the code.
"""

from __future__ import annotations

import ast
import ctypes
import hashlib
import inspect
import math
import operator
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

import numpy as np
from llvmlite import ir

from simulate.formulations import FORMULATIONS as ALL_FORMULATIONS
from simulate.formulations.base import Kernels
from simulate.kernels.abi import control_block, kernel_args, kernels_of
from simulate.models.base import Model

# the built-in formulations whose right-hand side is compiled here (velocity-naive's least
# squares is numba's; projection's loop too)
FORMULATIONS = tuple(name for name, cls in ALL_FORMULATIONS.items()
                     if cls.kind == "ode" and cls.kernels is not None and cls.kernels.translated and not cls.kernels.loop)
# the largest augmented system whose elimination is unrolled: its code grows as the cube of
# the size, and LLVM's time with it; numba's loops take larger ones (the built-in models': 4 to 6)
MAX_SYSTEM = 16
DOUBLE, INDEX, FLAG = ir.DoubleType(), ir.IntType(64), ir.IntType(1)
POINTER = DOUBLE.as_pointer()
RHS_TYPE = ir.FunctionType(ir.VoidType(), [POINTER, DOUBLE, POINTER, POINTER])  # CyRK's callback
ROWS_TYPE = ir.FunctionType(ir.VoidType(), [POINTER, POINTER, INDEX, POINTER, POINTER])  # t, Y, count, args, rows
ROWS_C_TYPE = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int64, ctypes.c_void_p,
                               ctypes.c_void_p)  # a foreign call: ctypes releases the GIL during it
LIBM = {"sin", "cos", "tan", "asin", "acos", "atan", "sinh", "cosh", "tanh", "exp", "log", "sqrt"}  # math.f: libm's f
LIBM_BINARY = {"atan2"}
FOLD = {ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul, ast.Div: operator.truediv,
        ast.Pow: operator.pow}
EMIT = {ast.Add: "fadd", ast.Sub: "fsub", ast.Mult: "fmul", ast.Div: "fdiv"}
# Python's comparisons of floats: false with a NaN, except !=
COMPARE = {ast.Lt: ("<", True), ast.LtE: ("<=", True), ast.Gt: (">", True), ast.GtE: (">=", True),
           ast.Eq: ("==", True), ast.NotEq: ("!=", False)}


class Untranslatable(Exception):
    """A model function does something the translation does not know."""


@dataclass
class Compiled:
    """A (model, formulation)'s compiled functions and the engine that holds their code."""

    engine: object
    rhs_address: int
    rows_address: int
    from_cache: bool  # the machine code was loaded, not compiled


_kernels: dict = {}  # (model, kernels' name) -> Compiled, kept alive: CyRK only holds an address
_sources: dict = {}  # (model, kernels' name) -> the IR's text or the Untranslatable it raised


def compiles(model: Model, formulation: str) -> bool:
    """Whether this module compiles ``formulation`` on ``model`` (else numba does): known
    from the IR alone, before anything is compiled."""
    kernels = kernels_of(formulation)
    return kernels.translated and not isinstance(_source(model, kernels), Untranslatable)


def rhs_address(model: Model, formulation: str) -> int:
    """The address of the compiled ``dy/dt`` of ``formulation`` on ``model``."""
    return _kernels_for(model, kernels_of(formulation)).rhs_address


def sample_rows_function(model: Model, formulation) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """``rows(t, Y)``: the recorded columns (``model.fields``) of the samples ``t``, ``Y`` of a
    run of ``formulation`` (an object), computed compiled over the whole block."""
    kernel = ROWS_C_TYPE(_kernels_for(model, formulation.kernels).rows_address)
    args, width = kernel_args(formulation, control_block()), len(model.fields)

    def rows(t: np.ndarray, Y: np.ndarray) -> np.ndarray:
        t, Y = np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(Y, dtype=np.float64)
        out = np.empty((len(t), width))
        kernel(t.ctypes.data, Y.ctypes.data, len(t), args.ctypes.data, out.ctypes.data)
        return out
    return rows


def _kernels_for(model: Model, kernels: Kernels) -> Compiled:
    key = (model.name, kernels.name)
    if key not in _kernels:
        source = _source(model, kernels)
        if isinstance(source, Untranslatable):
            raise source
        engine, from_cache = _engine(source)
        _kernels[key] = Compiled(engine, engine.get_function_address("rhs"), engine.get_function_address("rows"),
                                from_cache)
    return _kernels[key]


def _source(model: Model, kernels: Kernels) -> str | Untranslatable:
    """The IR of ``kernels`` on ``model`` as text, or the ``Untranslatable`` it met: from the
    cache (``_stored_source``), else translated and stored there."""
    key = (model.name, kernels.name)
    if key not in _sources:
        _sources[key] = _stored_source(model, kernels)
    return _sources[key]


UNTRANSLATABLE = "; untranslatable: "  # the first line of a cached verdict that the IR cannot be written


def _stored_source(model: Model, kernels: Kernels) -> str | Untranslatable:
    """``_module``'s text through the cache folder: translating costs 20 to 40 ms a kernel, in
    every process that asks whether a run compiles here (the study's choice of backends) or
    loads one. A file is named by a hash of all the translation reads (this module, the
    model's sizes, names and source files, the formulation's kernels, llvmlite's and Python's
    versions) and holds the SHA-256 of its name's key and text; any other is translated afresh."""
    from simulate.models.loader import cache_dir

    key = _source_key(model, kernels)
    if key is None:  # a function without a source file: nothing to key the cache on
        try:
            return str(_module(model, kernels))
        except Untranslatable as error:
            return error
    path = cache_dir("kernels") / f"{key}.ll"
    text = _cached(path, key)
    if text:
        source = text.decode()
        return Untranslatable(source.removeprefix(UNTRANSLATABLE)) if source.startswith(UNTRANSLATABLE) else source
    try:
        source = result = str(_module(model, kernels))
    except Untranslatable as error:
        source, result = UNTRANSLATABLE + str(error), error
    try:
        _store_cached(path, key, source.encode())
    except OSError:
        pass  # an unwritable cache: translated again next time
    return result


def _cached(path, key: str) -> bytes:
    """What ``_store_cached`` wrote at ``path`` under ``key``, or b"" for a file that is missing,
    unreadable, not trusted (``loader.trusted_file``) or whose SHA-256 of key and payload
    does not match (cut short, or another file put in its place)."""
    from simulate.models.loader import trusted_file

    try:
        stored = path.read_bytes() if trusted_file(path) else b""
    except OSError:
        return b""
    digest, payload = stored[:32], stored[32:]
    return payload if payload and hashlib.sha256(key.encode() + payload).digest() == digest else b""


def _store_cached(path, key: str, payload: bytes) -> None:
    """``payload`` at ``path`` after the SHA-256 of ``key`` and itself, written whole."""
    from analyze.locked_files import write_atomically

    write_atomically(path, hashlib.sha256(key.encode() + payload).digest() + payload)


def _source_key(model: Model, kernels: Kernels) -> str | None:
    import sys

    import llvmlite

    functions = [getattr(model, name) for name in ("phi", "mass_matrix", "forces", "constraint_matrix", "gamma",
                                                   "physical_reactions", "residual_values", "extra_values")]
    described = repr((model.name, model.coordinates, model.reactions, [prm.name for prm in model.parameters],
                      model.fields, model.phi is None, kernels, llvmlite.__version__, sys.version))
    digest = hashlib.sha256(described.encode())
    try:
        files = sorted({inspect.getsourcefile(fn) for fn in functions if fn is not None} | {__file__})
        for file in files:
            with open(file, "rb") as source:
                digest.update(b"\0" + source.read())
    except (TypeError, OSError):
        return None
    return "ir-" + digest.hexdigest()[:32]


# ---------------------------------------------------------------- translation of model functions


class _Translation:
    """One model function's body as IR, emitted where the builder stands: ``emit(builder,
    arguments)`` returns its outputs, flat, row by row (each a Python float when constant)."""

    def __init__(self, fn: Callable):
        if fn is None:
            raise Untranslatable("no function")
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(fn)))
        except (OSError, TypeError, SyntaxError) as error:
            raise Untranslatable(f"no source: {error}") from None
        definition = tree.body[0]
        if not isinstance(definition, ast.FunctionDef) or not definition.body:
            raise Untranslatable("not a plain function")
        *self.assignments, result = definition.body
        if not isinstance(result, ast.Return) or not all(
                isinstance(a, ast.Assign) and len(a.targets) == 1 and isinstance(a.targets[0], ast.Name)
                for a in self.assignments):
            raise Untranslatable("not straight-line assignments and one return")
        self.outputs = _array_items(result.value)
        self.arguments = [a.arg for a in definition.args.args]

    def emit(self, builder: ir.IRBuilder, arguments: dict) -> list:
        if not set(self.arguments) <= set(arguments):
            raise Untranslatable(f"arguments {', '.join(self.arguments)}")
        names = {name: arguments[name] for name in self.arguments}
        for assignment in self.assignments:
            names[assignment.targets[0].id] = _Expression(builder, names).value(assignment.value)
        expression = _Expression(builder, names)
        return [expression.value(node) for node in self.outputs]


def _array_items(node) -> list:
    """The items of ``numpy.array((a, b,))`` or ``numpy.array(((a, b,), (c, d,),))``, row by
    row; none for ``numpy.zeros(0)``."""
    if _is_call(node, "numpy", "zeros") and len(node.args) == 1 and _constant(node.args[0]) == 0:
        return []
    if not (_is_call(node, "numpy", "array") and len(node.args) == 1 and isinstance(node.args[0], ast.Tuple)):
        raise Untranslatable(f"returns {ast.unparse(node)}")
    items = node.args[0].elts
    if all(isinstance(item, ast.Tuple) for item in items):
        return [element for row in items for element in row.elts]
    return list(items)


def _is_call(node, module: str, name: str) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == name
            and isinstance(node.func.value, ast.Name) and node.func.value.id == module and not node.keywords)


def _constant(node):
    return node.value if isinstance(node, ast.Constant) else None


class _Expression:
    """Python's evaluation of one expression on floats, as IR: left to right as parsed,
    constants folded by Python itself (``(1/2)*x`` multiplies by 0.5, as Python does)."""

    def __init__(self, builder: ir.IRBuilder, names: dict):
        self.builder, self.names = builder, names

    def value(self, node):
        match node:
            case ast.Constant(value=bool()):
                raise Untranslatable(f"the constant {node.value!r}")
            case ast.Constant(value=int() | float() as number):
                return number
            case ast.Name(id=name) if name in self.names and not isinstance(self.names[name], list):
                return self.names[name]
            case ast.Subscript(value=ast.Name(id=name), slice=ast.Constant(value=int() as index)) \
                    if isinstance(self.names.get(name), list) and 0 <= index < len(self.names[name]):
                return self.names[name][index]
            case ast.Attribute(value=ast.Name(id="math"), attr="pi" | "e" as name):
                return getattr(math, name)
            case ast.UnaryOp(op=ast.USub()):
                operand = self.value(node.operand)
                return -operand if _folds(operand) else self.builder.fneg(operand)
            case ast.UnaryOp(op=ast.UAdd()):
                return self.value(node.operand)
            case ast.BinOp(op=op) if type(op) in FOLD:
                return self._binary(type(op), self.value(node.left), self.value(node.right))
            case ast.Call(func=ast.Attribute(value=ast.Name(id="math"), attr=name), args=args, keywords=[]) \
                    if (name in LIBM and len(args) == 1) or (name in LIBM_BINARY and len(args) == 2):
                return self._libm(name, [self.value(arg) for arg in args])
            case ast.Call(func=ast.Name(id="abs"), args=[arg], keywords=[]) if "abs" not in self.names:
                operand = self.value(arg)
                return abs(operand) if _folds(operand) else self._call("llvm.fabs.f64", [operand])
            case ast.IfExp():  # Python evaluates one branch; both are pure, so select is the same
                condition = self._condition(node.test)
                return self.builder.select(condition, self._double(self.value(node.body)),
                                           self._double(self.value(node.orelse)))
        raise Untranslatable(f"the expression {ast.unparse(node)}")

    def _binary(self, op, left, right):
        if _folds(left) and _folds(right):
            try:
                return FOLD[op](left, right)
            except (ArithmeticError, ValueError) as error:  # Python would raise at every call
                raise Untranslatable(f"a constant that Python cannot compute: {error}") from None
        left, right = self._double(left), self._double(right)
        if op is ast.Pow:  # Python's float ** float is libm's pow
            return self._call("pow", [left, right])
        return getattr(self.builder, EMIT[op])(left, right)

    def _libm(self, name: str, arguments: list):
        if all(_folds(a) for a in arguments):
            try:
                return getattr(math, name)(*arguments)
            except (ArithmeticError, ValueError) as error:
                raise Untranslatable(f"math.{name} of a constant: {error}") from None
        return self._call(name, [self._double(a) for a in arguments])

    def _condition(self, node):
        match node:
            case ast.Compare(left=left, ops=[op], comparators=[right]) if type(op) in COMPARE:
                a, b = self.value(left), self.value(right)
                symbol, ordered = COMPARE[type(op)]
                compare = self.builder.fcmp_ordered if ordered else self.builder.fcmp_unordered
                return compare(symbol, self._double(a), self._double(b))
        raise Untranslatable(f"the condition {ast.unparse(node)}")

    def _double(self, value):
        return ir.Constant(DOUBLE, float(value)) if _folds(value) else value

    def _call(self, name: str, arguments: list):
        return self.builder.call(_function(self.builder.module, name, len(arguments)), arguments)


def _folds(value) -> bool:
    return isinstance(value, (int, float))


def _function(module: ir.Module, name: str, arity: int) -> ir.Function:
    """The declaration of a libm function (or intrinsic) in ``module``. ``nobuiltin``: LLVM
    must call libm as Python does, not rewrite the call (``pow(x, 2.0)`` as ``x*x``, say)."""
    if name in module.globals:
        return module.globals[name]
    function = ir.Function(module, ir.FunctionType(DOUBLE, [DOUBLE] * arity), name)
    if not name.startswith("llvm."):
        function.attributes.add("nobuiltin")
    return function


# ---------------------------------------------------------------- the kernels' IR


def _module(model: Model, kernels: Kernels) -> ir.Module:
    """The IR of ``rhs`` (CyRK's callback) and ``rows`` (a block's recorded columns)."""
    functions = {name: _Translation(getattr(model, name)) for name in
                 ("mass_matrix", "forces", "constraint_matrix", "gamma", "physical_reactions", "residual_values",
                  "extra_values")}
    if kernels.system != "augmented":
        raise Untranslatable(f"the {kernels.system} system")
    feedback = kernels.feedback
    if feedback and model.phi is not None:
        functions["phi"] = _Translation(model.phi)
    n, k, n_p = len(model.coordinates), len(model.reactions), len(model.parameters)
    if n + k > MAX_SYSTEM:
        raise Untranslatable(f"an augmented system of {n + k} rows (at most {MAX_SYSTEM} are unrolled)")
    n_args = n_p + len(kernels.options) + 1
    module = ir.Module(name=f"{model.name}_{kernels.name}")
    size = n + k
    solve = _solve_function(module, size)

    def stack_arrays(builder):
        # in the entry block, before any branch: one stack frame a call, not an array a sample
        return builder.alloca(DOUBLE, size * size), builder.alloca(DOUBLE, size)

    def solution(builder, t, q, v, args, A, b) -> None:
        """``[dv/dt, lam]`` of the augmented system into ``b``, NaN if it is singular."""
        p = [_load(builder, args, i) for i in range(n_p)]
        named = {"t": t, "_q": q, "_v": v, "_p": p}
        M = functions["mass_matrix"].emit(builder, named)
        f = functions["forces"].emit(builder, named)
        G = functions["constraint_matrix"].emit(builder, named)
        c = functions["gamma"].emit(builder, named)
        if feedback:  # formulations.baumgarte's constraint_rhs, term by term
            omega, zeta = _load(builder, args, n_p), _load(builder, args, n_p + 1)
            scale = builder.fmul(builder.fmul(ir.Constant(DOUBLE, 2.0), zeta), omega)
            for i in range(k):
                for j in range(n):
                    c[i] = builder.fsub(_as_ir(c[i]), builder.fmul(builder.fmul(scale, _as_ir(G[i * n + j])), v[j]))
            if "phi" in functions:
                square = builder.fmul(omega, omega)
                for i, position in enumerate(functions["phi"].emit(builder, named)):
                    c[i] = builder.fsub(_as_ir(c[i]), builder.fmul(square, _as_ir(position)))
        entries = {}
        for i in range(n):  # [M -G^T; G 0] and [f; c], as AugmentedFormulation builds them
            for j in range(n):
                entries[i, j] = M[i * n + j]
        for i in range(k):
            for j in range(n):
                entries[n + i, j] = G[i * n + j]
                entries[j, n + i] = -G[i * n + j] if _folds(G[i * n + j]) else builder.fneg(G[i * n + j])
        for row in range(size):
            for column in range(size):
                _store(builder, A, row * size + column, entries.get((row, column), 0.0))
        for i, value in enumerate(f + c):
            _store(builder, b, i, value)
        solved = builder.call(solve, [A, b])
        with builder.if_then(builder.not_(solved), likely=False):
            for i in range(size):
                _store(builder, b, i, math.nan)

    _emit_rhs(module, n, n_args, solution, stack_arrays)
    _emit_rows(module, model, functions, solution, stack_arrays)
    return module


def _emit_rhs(module: ir.Module, n: int, n_args: int, solution, stack_arrays) -> None:
    """``rhs(dy, t, y, args)``: CyRK's callback, with the control block's stop and counts."""
    rhs = ir.Function(module, RHS_TYPE, "rhs")
    dy, t, y, args = rhs.args
    builder = ir.IRBuilder(rhs.append_basic_block("entry"))
    A, b = stack_arrays(builder)
    control = builder.inttoptr(builder.bitcast(_load(builder, args, n_args - 1), INDEX), POINTER)
    stopped = builder.fcmp_unordered("!=", _load(builder, control, 0), ir.Constant(DOUBLE, 0.0))
    with builder.if_else(stopped, likely=False) as (stop, go_on):
        with stop:
            for i in range(2 * n):
                _store(builder, dy, i, math.nan)
        with go_on:
            _store(builder, control, 1, t)
            _store(builder, control, 2, builder.fadd(_load(builder, control, 2), ir.Constant(DOUBLE, 1.0)))
            q, v = [_load(builder, y, i) for i in range(n)], [_load(builder, y, n + i) for i in range(n)]
            solution(builder, t, q, v, args, A, b)
            for i in range(n):
                _store(builder, dy, i, v[i])
                _store(builder, dy, n + i, _load(builder, b, i))
    builder.ret_void()


def _emit_rows(module: ir.Module, model: Model, functions: dict, solution, stack_arrays) -> None:
    """``rows(t, Y, count, args, out)``: each sample's recorded columns, ``model.fields``:
    t, the state, the reactions from the solution's multipliers, residuals, extras."""
    n, k, n_p, width = len(model.coordinates), len(model.reactions), len(model.parameters), len(model.fields)
    rows = ir.Function(module, ROWS_TYPE, "rows")
    times, states, count, args, out = rows.args
    entry = rows.append_basic_block("entry")
    sample, done = rows.append_basic_block("sample"), rows.append_basic_block("done")
    builder = ir.IRBuilder(entry)
    A, b = stack_arrays(builder)
    builder.cbranch(builder.icmp_signed(">", count, ir.Constant(INDEX, 0)), sample, done)
    builder.position_at_end(sample)
    s = builder.phi(INDEX)
    s.add_incoming(ir.Constant(INDEX, 0), entry)
    t = builder.load(builder.gep(times, [s]))
    state = builder.gep(states, [builder.mul(s, ir.Constant(INDEX, 2 * n))])
    row = builder.gep(out, [builder.mul(s, ir.Constant(INDEX, width))])
    Y = [_load(builder, state, i) for i in range(2 * n)]
    q, v = Y[:n], Y[n:]
    solution(builder, t, q, v, args, A, b)
    lam = [_load(builder, b, n + i) for i in range(k)]
    named = {"t": t, "_q": q, "_v": v, "_lam": lam, "_p": [_load(builder, args, i) for i in range(n_p)]}
    values = [t, *Y] + [value for name in ("physical_reactions", "residual_values", "extra_values")
                        for value in functions[name].emit(builder, named)]
    if len(values) != width:
        raise Untranslatable(f"{len(values)} recorded columns, the model has {width}")
    for column, value in enumerate(values):
        _store(builder, row, column, value)
    following = builder.add(s, ir.Constant(INDEX, 1))
    s.add_incoming(following, builder.block)
    builder.cbranch(builder.icmp_signed("<", following, count), sample, done)
    builder.position_at_end(done)
    builder.ret_void()


def _solve_function(module: ir.Module, size: int) -> ir.Function:
    """``solve(A, b)``: ``formulations.elimination.solve_in_place`` on a ``size`` x ``size``
    array, unrolled: the same pivots, eliminations and skipped zero factors. False if singular.

    Written here as a generator, not translated from that function: the elimination branches
    on the values (which row pivots, a singular column's early exit, a zero factor's skipped
    row) and indexes rows by the chosen pivot, which neither a trace on symbolic values
    (Python asks each branch for a bool) nor the straight-line translation of the model
    functions (``_Translation``) can follow. Unrolled, each branch becomes a ``select``
    (a row swap with itself when there is no pivoting), which leaves the arithmetic as it is;
    tests/test_elimination.py proves the two alike bit for bit."""
    solve = ir.Function(module, ir.FunctionType(FLAG, [POINTER, POINTER]), "solve")
    solve.linkage = "internal"
    A, b = solve.args
    builder = ir.IRBuilder(solve.append_basic_block("entry"))
    singular = solve.append_basic_block("singular")

    def at(row, column):  # row: a constant or a runtime index
        index = builder.add(builder.mul(row, ir.Constant(INDEX, size)), ir.Constant(INDEX, column)) \
            if isinstance(row, ir.Value) else ir.Constant(INDEX, row * size + column)
        return builder.gep(A, [index])

    for col in range(size):
        pivot, largest = ir.Constant(INDEX, col), builder.call(_function(module, "llvm.fabs.f64", 1),
                                                               [builder.load(at(col, col))])
        for row in range(col + 1, size):  # the first largest |A[row, col]|, as Python's strict >
            candidate = builder.call(_function(module, "llvm.fabs.f64", 1), [builder.load(at(row, col))])
            larger = builder.fcmp_ordered(">", candidate, largest)
            pivot = builder.select(larger, ir.Constant(INDEX, row), pivot)
            largest = builder.select(larger, candidate, largest)
        regular = solve.append_basic_block(f"column{col}")
        builder.cbranch(builder.fcmp_ordered("==", builder.load(at(pivot, col)), ir.Constant(DOUBLE, 0.0)),
                        singular, regular)
        builder.position_at_end(regular)
        for j in range(size):  # swap rows col and pivot (the same row when pivot == col)
            upper, lower = at(col, j), at(pivot, j)
            upper_value, lower_value = builder.load(upper), builder.load(lower)
            builder.store(lower_value, upper)
            builder.store(upper_value, lower)
        pivot_b = builder.gep(b, [pivot])
        b_col, b_pivot = builder.load(builder.gep(b, [ir.Constant(INDEX, col)])), builder.load(pivot_b)
        builder.store(b_pivot, builder.gep(b, [ir.Constant(INDEX, col)]))
        builder.store(b_col, pivot_b)
        pivot_value, pivot_rhs = builder.load(at(col, col)), _load(builder, b, col)
        for row in range(col + 1, size):
            factor = builder.fdiv(builder.load(at(row, col)), pivot_value)
            eliminate = builder.fcmp_unordered("!=", factor, ir.Constant(DOUBLE, 0.0))  # else skipped
            for j in range(col, size):
                old = builder.load(at(row, j))
                new = builder.fsub(old, builder.fmul(factor, builder.load(at(col, j))))
                builder.store(builder.select(eliminate, new, old), at(row, j))
            old = _load(builder, b, row)
            _store(builder, b, row, builder.select(eliminate, builder.fsub(old, builder.fmul(factor, pivot_rhs)), old))
    for row in range(size - 1, -1, -1):
        total = _load(builder, b, row)
        for j in range(row + 1, size):
            total = builder.fsub(total, builder.fmul(builder.load(at(row, j)), _load(builder, b, j)))
        _store(builder, b, row, builder.fdiv(total, builder.load(at(row, row))))
    builder.ret(ir.Constant(FLAG, 1))
    builder.position_at_end(singular)
    builder.ret(ir.Constant(FLAG, 0))
    return solve


def _as_ir(value):
    return ir.Constant(DOUBLE, float(value)) if _folds(value) else value


def _load(builder: ir.IRBuilder, array, index: int):
    return builder.load(builder.gep(array, [ir.Constant(INDEX, index)]))


def _store(builder: ir.IRBuilder, array, index: int, value) -> None:
    builder.store(_as_ir(value), builder.gep(array, [ir.Constant(INDEX, index)]))


# ---------------------------------------------------------------- compilation, cached


@cache
def _llvm():
    """llvmlite's binding, initialized, and this machine's target (once per process)."""
    import llvmlite
    import llvmlite.binding as llvm

    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    cpu, features = llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()
    machine = llvm.Target.from_default_triple().create_target_machine(cpu=cpu, features=features, opt=3)
    return llvm, machine, f"{llvmlite.__version__} {llvm.get_default_triple()} {cpu} {features}"


def _engine(source: str):
    """An execution engine with ``source`` (IR) compiled in, and whether its code came from
    the cache. A cache file ``KEY.o`` is the object code after the SHA-256 of its name's key
    and the code: one that does not match (cut short, or another kernel's file put in its
    place) is compiled afresh, since LLVM would abort the process on it; nor is a file used
    that someone else could have written (``loader.trusted_file``)."""
    llvm, machine, target = _llvm()
    from simulate.models.loader import cache_dir

    key = hashlib.sha256(f"{target}\n{source}".encode()).hexdigest()[:32]
    path = cache_dir("kernels") / f"{key}.o"
    code = _cached(path, key)
    if code:
        engine = llvm.create_mcjit_compiler(llvm.parse_assembly(""), machine)
        engine.add_object_file(llvm.ObjectFileRef.from_data(code))
        engine.finalize_object()
        return engine, True
    module = llvm.parse_assembly(source)
    module.verify()
    passes = llvm.create_pass_builder(machine, llvm.create_pipeline_tuning_options(speed_level=3))
    passes.getModulePassManager().run(module, passes)
    engine = llvm.create_mcjit_compiler(module, machine)
    engine.set_object_cache(
        lambda _module, code: _store_cached(path, key, code),
        lambda _module: None)
    engine.finalize_object()
    return engine, False


__all__ = ["FORMULATIONS", "Untranslatable", "compiles", "rhs_address", "sample_rows_function"]
