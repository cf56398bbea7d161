"""The analysis side's expression evaluator: what it computes, and what it refuses."""

import math

import numpy as np
import pytest

from analyze.expressions import ExpressionError, parse


def test_evaluates_over_columns_and_parameters():
    x, y = np.array([0.6, 1.0]), np.array([0.8, 2.0])
    value = parse("x**2 + y**2 - length**2").evaluate({"x": x, "y": y, "length": 1.0})
    np.testing.assert_allclose(value, [0.0, 4.0], atol=1e-15)


def test_sympy_syntax():
    import sympy
    a, b = sympy.symbols("a b")
    text = str(sympy.sqrt(sympy.Abs(a)) * sympy.atan2(b, a) + sympy.pi * sympy.exp(1) + sympy.Rational(1, 2) * b)
    got = parse(text).evaluate({"a": -2.0, "b": 3.0})
    assert got == pytest.approx(math.sqrt(2) * math.atan2(3, -2) + math.pi * math.e + 1.5, rel=1e-15)


def test_constants_broadcast_and_no_exceptions_from_arithmetic():
    assert parse("0").evaluate({}, size=3).tolist() == [0.0, 0.0, 0.0]
    assert np.isinf(parse("1/0 + 0**-1").evaluate({}))
    assert np.isinf(parse("9**9**9").evaluate({}))  # floats: no huge integer is ever built


@pytest.mark.parametrize("text", [
    '__import__("os").system("true")', "x.real", "x.__class__", "(1).__class__.__bases__", "x[0]", "lambda: 1",
    '"text"', "open('f')", "eval('1')", "f(x)", "sin(x, y)", "sin(x=1)", "sin(*x)", "x if x else 1", "x == 1",
    "x and y", "[1]", "{1: 2}", "(x := 1)", "x; y", "sin", "_secret", "1j", "True", "((((",
])
def test_refuses_anything_but_arithmetic(text):
    with pytest.raises(ExpressionError, match="expression"):
        parse(text)


def test_unknown_names_are_named():
    with pytest.raises(ExpressionError, match="unknown name 'z'"):
        parse("x + z", names={"x"})
    with pytest.raises(ExpressionError, match="unknown name 'z'"):
        parse("x + z").evaluate({"x": 1.0})


def test_size_limits():
    with pytest.raises(ExpressionError, match="longer than"):
        parse("x+" * 20_000 + "x")
    with pytest.raises(ExpressionError):
        parse("(" * 500 + "x" + ")" * 500 + "+1" * 3000)
