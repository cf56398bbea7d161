"""A small, safe evaluator for the formulas a recording carries.

A recording describes its model (``docs/model-description.md``): each residual, conserved
quantity and drawn point is an expression of the recorded fields and the run's parameters,
such as ``x**2 + y**2 - length**2``. The bytes of a recording are not ours to trust, so
these strings are never given to ``eval``: they are parsed with ``ast`` and only a
whitelist is accepted (numbers, names, ``+ - * / ** %``, unary signs and calls of the
functions in ``FUNCTIONS``); everything else (attribute access, subscripts, keywords,
lambdas, strings, ``__import__``...) is refused with ``ExpressionError`` before anything
is evaluated. The tree is then walked here, over numpy columns, under ``np.errstate``.

    >>> from analyze.expressions import parse
    >>> parse("x**2 + y**2 - length**2").evaluate({"x": xs, "y": ys, "length": 1.0})

The syntax is what sympy's ``str()`` prints (``sqrt``, ``Abs``, ``atan2``, ``pi``, ``E``),
so a model declared with sympy describes itself without a printer of its own.
"""

from __future__ import annotations

import ast
from collections.abc import Collection, Mapping
from dataclasses import dataclass

import numpy as np

MAX_LENGTH = 20_000  # characters: a model's formulas are a few hundred; more is not a formula
MAX_NODES = 5_000
MAX_INTEGER = int(np.finfo(float).max)  # 309 digits: beyond, an integer has no float

FUNCTIONS = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "asin": np.arcsin, "acos": np.arccos, "atan": np.arctan,
    "atan2": np.arctan2, "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "log": np.log,
    "sqrt": np.sqrt, "abs": np.abs, "Abs": np.abs, "hypot": np.hypot, "sign": np.sign,
    "min": np.minimum, "Min": np.minimum, "max": np.maximum, "Max": np.maximum,
}
ARITY = {"atan2": 2, "hypot": 2, "min": 2, "Min": 2, "max": 2, "Max": 2}  # the rest take one argument
CONSTANTS = {"pi": np.pi, "E": np.e}
# numpy's operators, not Python's: 1/0 and 0**-1 give inf (under errstate), never an exception
BINARY = {ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply, ast.Div: np.true_divide,
          ast.Pow: np.power, ast.Mod: np.fmod}
UNARY = {ast.USub: np.negative, ast.UAdd: np.positive}


class ExpressionError(ValueError):
    """An expression that is not in the accepted syntax, or names what is not given; the
    message quotes the expression and says what is wrong."""


@dataclass(frozen=True)
class Expression:
    """A parsed, validated expression; ``names`` are the free names it uses."""

    text: str
    tree: ast.expr
    names: frozenset[str]

    def evaluate(self, values: Mapping[str, float | np.ndarray], size: int | None = None) -> np.ndarray | float:
        """The value over ``values`` (name -> number or numpy column); with ``size``, always
        a float array of that length (a constant expression is broadcast)."""
        missing = sorted(self.names - values.keys())
        if missing:
            raise ExpressionError(f"expression {_quoted(self.text)}: unknown name {', '.join(map(repr, missing))}")
        with np.errstate(all="ignore"):
            result = _walk(self.tree, values)
        if size is None:
            return result
        return np.broadcast_to(np.asarray(result, dtype=float), (size,)).astype(float, copy=False)


def parse(text: str, names: Collection[str] | None = None) -> Expression:
    """Parse and validate ``text``; with ``names`` (best a set: many formulas check against
    one), every free name must be among them."""
    if not isinstance(text, str):
        raise ExpressionError(f"an expression must be a string, got {repr(text)[:80]}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"expression of {len(text)} characters is longer than {MAX_LENGTH}")
    try:
        tree = ast.parse(text.strip(), mode="eval").body
    except (SyntaxError, ValueError, RecursionError, MemoryError) as error:
        detail = getattr(error, "msg", None) or str(error) or "nested too deeply"  # MemoryError: the parser's stack
        detail = detail.split(";")[0][:120]  # Python's advice on its integer-string limit is not ours to give
        raise ExpressionError(f"expression {_quoted(text)} is not valid: {detail}") from None
    used: set[str] = set()
    nodes = list(ast.walk(tree))
    if len(nodes) > MAX_NODES:
        raise ExpressionError(f"expression {_quoted(text)} has more than {MAX_NODES} terms")
    callees = {id(node.func) for node in nodes if isinstance(node, ast.Call)}
    for node in nodes:
        _check(node, text, used, id(node) in callees)
    if names is not None:  # a set is looked up as it is: a copy per formula made a description's cost its size squared
        unknown = sorted(used.difference(names) if isinstance(names, (set, frozenset)) else used - set(names))
        if unknown:
            raise ExpressionError(f"expression {_quoted(text)}: unknown name {', '.join(map(repr, unknown))}"
                                  f" (known: {', '.join(sorted(names))})")
    return Expression(text, tree, frozenset(used))


def _quoted(text: str, most: int = 80) -> str:
    """``text`` quoted for a message, cut to ``most`` characters: a message is one short line."""
    return repr(text) if len(text) <= most else f"{text[:most]!r}... ({len(text)} characters)"


def evaluate(text: str, values: Mapping[str, float | np.ndarray], size: int | None = None):
    """``parse(text).evaluate(values, size)``."""
    return parse(text).evaluate(values, size)


NODE_NAMES = {ast.Attribute: "attribute access", ast.Subscript: "subscripting", ast.Lambda: "a lambda",
              ast.Compare: "a comparison", ast.BoolOp: "a boolean operator", ast.IfExp: "a conditional",
              ast.NamedExpr: "an assignment"}


def _check(node: ast.AST, text: str, used: set[str], called: bool) -> None:
    refuse = lambda what: ExpressionError(f"expression {_quoted(text)}: {what} is not allowed")  # noqa: E731
    if isinstance(node, ast.Constant):
        if type(node.value) not in (int, float):
            raise refuse(f"the constant {repr(node.value)[:80]}")
        if type(node.value) is int and abs(node.value) > MAX_INTEGER:  # a float would overflow
            raise ExpressionError(f"expression {_quoted(text)}: an integer of {len(str(node.value))} digits "
                                  "is beyond a float's range")
    elif isinstance(node, ast.Name):
        if node.id.startswith("_"):
            raise refuse(f"the name {node.id!r}")
        if node.id in FUNCTIONS and not called:
            raise refuse(f"the function {node.id!r} used as a value")
        if node.id not in CONSTANTS and node.id not in FUNCTIONS:
            used.add(node.id)
    elif isinstance(node, ast.BinOp):
        if type(node.op) not in BINARY:
            raise refuse(f"the operator {type(node.op).__name__}")
    elif isinstance(node, ast.UnaryOp):
        if type(node.op) not in UNARY:
            raise refuse(f"the operator {type(node.op).__name__}")
    elif isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            called = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise refuse(f"calling {called!r} (functions: {', '.join(sorted(FUNCTIONS))})")
        if node.keywords or any(isinstance(arg, ast.Starred) for arg in node.args):
            raise refuse(f"keyword or starred arguments to {node.func.id!r}")
        if len(node.args) != ARITY.get(node.func.id, 1):
            raise refuse(f"{node.func.id!r} with {len(node.args)} arguments")
    elif isinstance(node, (ast.operator, ast.unaryop, ast.Load)):
        pass  # the operator and context children of the nodes above, already checked
    else:
        raise refuse(NODE_NAMES.get(type(node), f"a {type(node).__name__} expression"))


def _walk(root: ast.expr, values: Mapping[str, float | np.ndarray]):
    """The tree's value, walked with a stack of its own rather than Python's: a formula
    nested a thousand deep (a flat sum of a thousand terms is one) evaluates like any other."""
    results: list = []
    pending: list[tuple[ast.expr, bool]] = [(root, False)]
    while pending:
        node, children_done = pending.pop()
        if isinstance(node, ast.Constant):
            results.append(np.float64(node.value))
            continue
        if isinstance(node, ast.Name):
            value = CONSTANTS[node.id] if node.id in CONSTANTS else values[node.id]
            results.append(value if isinstance(value, np.ndarray) else np.float64(value))
            continue
        children = ((node.left, node.right) if isinstance(node, ast.BinOp) else
                    (node.operand,) if isinstance(node, ast.UnaryOp) else node.args)  # ast.Call, checked by parse
        if not children_done:
            pending.append((node, True))
            pending.extend((child, False) for child in reversed(children))
            continue
        arguments = results[len(results) - len(children):]
        del results[len(results) - len(children):]
        if isinstance(node, ast.BinOp):
            results.append(BINARY[type(node.op)](*arguments))
        elif isinstance(node, ast.UnaryOp):
            results.append(UNARY[type(node.op)](*arguments))
        else:
            results.append(FUNCTIONS[node.func.id](*arguments))
    return results[0]


__all__ = ["Expression", "ExpressionError", "parse", "evaluate", "FUNCTIONS", "CONSTANTS"]
