"""The safe expression parser: what it accepts equals NumPy truth; what it refuses, it names."""

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curvetrack.curves import ExpressionError, curve_from_expression, parse
from curvetrack.curves.library import NAMED_CURVES


def evaluate(text, x, y):
    sx, sy = ca.SX.sym("x"), ca.SX.sym("y")
    f = ca.Function("f", [sx, sy], [parse(text).to_casadi({"x": sx, "y": sy})])
    return float(f(x, y))


@pytest.mark.parametrize(
    "text, reference",
    [
        ("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1", lambda x, y: 0.5 * x**4 - 0.6 * x**2 * y**2 + 0.3 * y**4 - 1),
        ("-x**2", lambda x, y: -(x**2)),  # ** binds tighter than unary minus, as in Python
        ("2**-1*x", lambda x, y: 0.5 * x),
        ("2**3**2", lambda x, y: 2.0**9),  # right-associative
        ("x - y - 1", lambda x, y: x - y - 1),  # left-associative
        ("x / y / 2", lambda x, y: x / y / 2),
        ("sin(x)*cos(y) + exp(-abs(x)) + sqrt(1 + y**2) + tanh(x*y) + log(2 + x**2)",
         lambda x, y: np.sin(x) * np.cos(y) + np.exp(-abs(x)) + np.sqrt(1 + y**2) + np.tanh(x * y) + np.log(2 + x**2)),
        ("atan2(y, x) + pi", lambda x, y: np.arctan2(y, x) + np.pi),
        ("1.5e-1*x + .5 + 3.", lambda x, y: 0.15 * x + 0.5 + 3.0),
        ("+x", lambda x, y: x),
    ],
)
def test_matches_numpy(text, reference):
    for x, y in [(0.3, -1.2), (1.7, 0.4), (-2.0, 2.5)]:
        assert evaluate(text, x, y) == pytest.approx(reference(x, y), rel=1e-12, abs=1e-12)


@given(st.floats(-5, 5), st.floats(-5, 5))
@settings(max_examples=200, deadline=None)
def test_named_curves_match_their_formulas(x, y):
    quartic = 0.5 * x**4 - 0.6 * x**2 * y**2 + 0.3 * y**4 - 1
    star = 0.05 * y**6 + 4 * x**2 * y**4 + 4 * x**4 * y**2 + 0.05 * x**6 - 1.7**6
    assert evaluate(NAMED_CURVES["quartic-small"], x, y) == pytest.approx(quartic, rel=1e-12, abs=1e-9)
    assert evaluate(NAMED_CURVES["star"], x, y) == pytest.approx(star, rel=1e-12, abs=1e-9)


HOSTILE = [
    "__import__('os').system('echo hi')",
    "__import__",
    "x.__class__",
    "os.system",
    "lambda: 1",
    "x; y",
    "[x]",
    "{x}",
    "x if y else 1",
    "eval('1')",
    "exec",
    "open('/etc/passwd')",
    "x ** 1e6",
    "1e999",
    "'x'",
    "x^2",
    "",
    "   ",
    "sin",
    "sin()",
    "sin(x, y)",
    "atan2(x)",
    "x y",
    "(x",
    "x)",
    "x +",
    "2 * * x",
    "z + x",
    "t",
    "x @ y",
    "x // y",
    "x % y",
    "x == y",
    "\\x",
    "x\n import os",
    "(" * 500 + "x" + ")" * 500,
    "+".join(["x"] * 3000),
    "-" * 300 + "x",
]


@pytest.mark.parametrize("text", HOSTILE)
def test_refuses_hostile_or_malformed_text(text):
    with pytest.raises(ExpressionError) as info:
        parse(text)
    message = str(info.value)
    assert "\n" not in message and message.startswith(("refused", "expected"))


def test_error_names_what_and_where():
    with pytest.raises(ExpressionError, match=r"refused '__import__' at column 5: unknown function"):
        parse("1 + __import__(x)")
    with pytest.raises(ExpressionError, match=r"use \*\* for powers"):
        parse("x^2")
    with pytest.raises(ExpressionError, match=r"unknown name"):
        parse("x + z")


def test_variables_are_configurable():
    expr = parse("z - t*x", variables=("x", "y", "z", "t"))
    assert expr.used == {"x", "z", "t"}


def test_not_a_string_is_refused():
    with pytest.raises(ExpressionError):
        parse(3)  # type: ignore[arg-type]


def test_curve_gradient_and_hessian_are_exact():
    curve = curve_from_expression("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1")
    rng = np.random.default_rng(3)
    points = rng.uniform(-3, 3, size=(50, 2))
    x, y = points.T
    grad = np.stack([2 * x**3 - 1.2 * x * y**2, -1.2 * x**2 * y + 1.2 * y**3], axis=-1)
    hess = np.stack([np.stack([6 * x**2 - 1.2 * y**2, -2.4 * x * y], -1),
                     np.stack([-2.4 * x * y, -1.2 * x**2 + 3.6 * y**2], -1)], -2)
    np.testing.assert_allclose(curve.gradient(points), grad, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(curve.hessian(points), hess, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(curve.W(points[None]), [np.sum(curve.alpha(points) ** 2)])
