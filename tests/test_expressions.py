"""The ``${expression}`` evaluator (sim/loader/expressions.py): every operator and function against Python's own
arithmetic and math module on the same numbers, precedence as Python's, types kept (int // int is an int), and
bad arithmetic a UserError; then the same expressions through a diagram's ``params``."""

from __future__ import annotations

import math
import operator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import sim
from sim.errors import UserError
from sim.loader import loads
from sim.loader.expressions import CONSTANTS, FUNCTIONS, evaluate

OPERATORS = {"+": operator.add, "-": operator.sub, "*": operator.mul, "/": operator.truediv,
             "//": operator.floordiv, "%": operator.mod, "**": operator.pow}
PAIRS = [(7, 2), (-7, 2), (7, -2), (-7, -2), (2, 10), (7.5, 2), (-7.5, 2.25), (0.1, 0.2), (3, 0.5), (1e300, 10)]


def same(ours, python):
    """Bit for bit and of the same type (an int stays an int, a float a float)."""
    assert type(ours) is type(python), (ours, python)
    assert ours == python or (math.isnan(ours) and math.isnan(python)), (ours, python)


@pytest.mark.parametrize("op", list(OPERATORS))
@pytest.mark.parametrize("a,b", PAIRS)
def test_each_operator_as_python_on_literals_and_names(op, a, b):
    try:
        python = OPERATORS[op](a, b)
    except OverflowError:
        with pytest.raises(UserError, match="beyond the range of floats"):
            evaluate(f"({a!r}) {op} ({b!r})", {})
        return
    if isinstance(python, complex):              # a negative float to a fractional power: refused, not complex
        with pytest.raises(UserError, match="not a real number"):
            evaluate(f"({a!r}) {op} ({b!r})", {})
        return
    same(evaluate(f"({a!r}) {op} ({b!r})", {}), python)
    same(evaluate(f"x {op} y", {"x": a, "y": b}), python)


def test_the_operator_and_function_tables_are_the_documented_ones():
    assert set(FUNCTIONS) == {"min", "max", "abs", "sqrt", "sin", "cos", "tan", "radians", "degrees"}
    assert CONSTANTS == {"pi": math.pi, "inf": math.inf}


@pytest.mark.parametrize("expr,python", [
    ("min(3, -2.5)", min(3, -2.5)), ("min(4, 1, 2)", 1), ("max(3, -2.5)", 3), ("max(1.5, 7, 2)", 7),
    ("abs(-4)", 4), ("abs(-2.5)", 2.5), ("sqrt(2)", math.sqrt(2)), ("sqrt(0.25)", 0.5),
    ("sin(0.7)", math.sin(0.7)), ("cos(0.7)", math.cos(0.7)), ("tan(0.7)", math.tan(0.7)),
    ("radians(35)", math.radians(35)), ("degrees(1.2)", math.degrees(1.2)),
    ("pi", math.pi), ("2 * pi", 2 * math.pi), ("inf", math.inf), ("-inf", -math.inf), ("1 / inf", 0.0),
    ("sin(pi / 6)", math.sin(math.pi / 6)), ("degrees(radians(45))", math.degrees(math.radians(45))),
    ("35 / 45 * pi / 180", 35 / 45 * math.pi / 180),
])
def test_every_function_and_constant_as_the_math_module(expr, python):
    same(evaluate(expr, {}), python)


@pytest.mark.parametrize("expr,python", [
    ("2 + 3 * 4 ** 2", 2 + 3 * 4 ** 2), ("-2 ** 2", -2 ** 2), ("2 ** -1", 2 ** -1), ("2 ** 3 ** 2", 2 ** 3 ** 2),
    ("(1 + 2) * 3", (1 + 2) * 3), ("10 - 4 - 3", 10 - 4 - 3), ("64 / 4 / 2", 64 / 4 / 2), ("17 // 5 % 3", 17 // 5 % 3),
    ("-7 // 2 * 2 + -7 % 2", -7 // 2 * 2 + -7 % 2), ("+5 - -3", +5 - -3), ("1e-3 * 5", 1e-3 * 5),
    ("max(1, 2) ** min(3, 2)", max(1, 2) ** min(3, 2)), ("abs(-3) // 2", abs(-3) // 2),
])
def test_precedence_and_associativity_as_python(expr, python):
    same(evaluate(expr, {}), python)


@pytest.mark.parametrize("expr,match", [
    ("1 / 0", "cannot evaluate"), ("5 // 0", "cannot evaluate"), ("5 % 0", "cannot evaluate"),
    ("sqrt(-1)", "cannot evaluate"), ("(-8) ** 0.5", "not a real number"), ("10.0 ** 400", "beyond the range"),
    ("2 ** 64", "exceeds 2\\*\\*63"), ("min()", "cannot evaluate"), ("exp(1)", "unsupported expression"),
    ("x.real", "unsupported expression"), ("1 < 2", "unsupported expression"), ("'a' + 'b'", "unsupported"),
    ("nope + 1", "unknown parameter 'nope'"), ("s * 2", "not a number"),
])
def test_bad_arithmetic_is_a_user_error(expr, match):
    with pytest.raises(UserError, match=match):
        evaluate(expr, {"s": "text", "x": 1.0})


NUMBERS = st.one_of(st.integers(-10**6, 10**6), st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False))


@settings(derandomize=True, max_examples=300, deadline=None)
@given(a=NUMBERS, b=NUMBERS, op=st.sampled_from(list(OPERATORS)[:6]))
def test_random_numbers_each_operator_as_python(a, b, op):
    try:
        python = OPERATORS[op](a, b)
    except ZeroDivisionError:
        with pytest.raises(UserError, match="cannot evaluate"):
            evaluate(f"x {op} y", {"x": a, "y": b})
        return
    same(evaluate(f"x {op} y", {"x": a, "y": b}), python)


def test_expressions_in_a_diagram_give_the_block_the_python_value():
    d = loads("""
dt: 1.0
duration: 2.0
params: {a: 7, b: 2.5, deg: 35}
blocks:
  c1: {type: Constant, value: "${a // 2 + a % 3 - b ** 2}"}
  c2: {type: Constant, value: "${max(a, b) * sqrt(b) / radians(deg)}"}
  c3: {type: Constant, value: -$b}
""")
    r = sim.run(d)
    assert r["c1.y"].tolist() == [7 // 2 + 7 % 3 - 2.5 ** 2] * 2
    assert r["c2.y"].tolist() == [max(7, 2.5) * math.sqrt(2.5) / math.radians(35)] * 2
    assert r["c3.y"].tolist() == [-2.5] * 2
