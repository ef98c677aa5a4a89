"""Law (5.6) and the closed-loop models: properties over many random inputs, exact Jacobians."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from curvetrack.curves import named_curve
from curvetrack.dynamics import make_dynamics
from curvetrack.fields import ParameterizedFieldLaw

CURVES = ["quartic-small", "quartic-big", "star", "circle", "ellipse"]
points_strategy = arrays(np.float64, (16, 2), elements=st.floats(-4, 4))
theta_strategy = arrays(np.float64, (16, 2), elements=st.floats(-1, 1))


def _away_from_singular(curve, points):
    return np.linalg.norm(curve.gradient(points), axis=-1) > 1e-3


@pytest.mark.parametrize("name", CURVES)
@given(points=points_strategy, theta=theta_strategy)
@settings(max_examples=30, deadline=None)
def test_circulation_is_orthogonal_to_gradient_and_speed_bounded(name, points, theta):
    curve = named_curve(name)
    law = ParameterizedFieldLaw(curve)
    keep = _away_from_singular(curve, points)
    points, theta = points[keep], theta[keep]
    if len(points) == 0:
        return
    grad = curve.gradient(points)
    unit = grad / np.linalg.norm(grad, axis=-1, keepdims=True)
    normal, tangent = law.velocity(points, np.c_[np.ones(len(points)), np.zeros(len(points))]), \
        law.velocity(points, np.c_[np.zeros(len(points)), np.ones(len(points))])
    np.testing.assert_allclose(np.sum(tangent * unit, axis=-1), 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(tangent, axis=-1), 1.0, rtol=1e-6)
    # The convergence term is G(alpha) grad/|grad| with G = tanh(-alpha).
    np.testing.assert_allclose(normal, np.tanh(-curve.alpha(points))[:, None] * unit, rtol=1e-6, atol=1e-9)
    speed = np.linalg.norm(law.velocity(points, theta), axis=-1)
    bound = np.sqrt(theta[:, 0] ** 2 + theta[:, 1] ** 2)  # orthogonal components, |tanh| < 1
    assert np.all(speed <= bound + 1e-9)
    assert np.all(speed <= np.sqrt(2) + 1e-9)


@pytest.mark.parametrize("name", CURVES)
def test_normal_term_vanishes_on_the_curve(name):
    curve = named_curve(name)
    law = ParameterizedFieldLaw(curve)
    # Points on the curve: bisect alpha along rays from the origin (inside, alpha < 0).
    angles = np.linspace(0, 2 * np.pi, 37)[:-1]
    directions = np.c_[np.cos(angles), np.sin(angles)]
    lo, hi = np.zeros(len(angles)), np.full(len(angles), 10.0)
    for _ in range(80):
        mid = (lo + hi) / 2
        outside = curve.alpha(directions * mid[:, None]) > 0
        hi = np.where(outside, mid, hi)
        lo = np.where(outside, lo, mid)
    on_curve = directions * ((lo + hi) / 2)[:, None]
    assert np.max(np.abs(curve.alpha(on_curve))) < 1e-9
    theta = np.tile([0.7, 0.0], (len(on_curve), 1))
    assert np.max(np.abs(law.velocity(on_curve, theta))) < 1e-9
    # and the circulation term alone is a unit tangent there
    theta = np.tile([0.7, 0.4], (len(on_curve), 1))
    np.testing.assert_allclose(np.linalg.norm(law.velocity(on_curve, theta), axis=-1), 0.4, rtol=1e-8)


def _finite_difference_jacobian(function, points, h=1e-6):
    columns = []
    for k in range(2):
        step = np.zeros(2)
        step[k] = h
        columns.append((function(points + step) - function(points - step)) / (2 * h))
    return np.stack(columns, axis=-1)


@pytest.mark.parametrize("name", CURVES)
def test_jacobian_against_finite_differences(name):
    curve = named_curve(name)
    law = ParameterizedFieldLaw(curve)
    rng = np.random.default_rng(7)
    points = rng.uniform(-3, 3, size=(40, 2))
    points = points[_away_from_singular(curve, points)]
    theta = rng.uniform(-1, 1, size=(len(points), 2))
    exact = law.jacobian(points, theta)
    numeric = _finite_difference_jacobian(lambda p: law.velocity(p, theta), points)
    np.testing.assert_allclose(exact, numeric, rtol=1e-5, atol=1e-6)


def test_double_integrator_model():
    law = ParameterizedFieldLaw(named_curve("quartic-small"))
    double = make_dynamics("double", law, kv=2.0)
    rng = np.random.default_rng(11)
    state = np.c_[rng.uniform(-2, 2, size=(10, 2)), rng.uniform(-1, 1, size=(10, 2))]
    theta = rng.uniform(-1, 1, size=(10, 2))
    import casadi as ca

    x, th = ca.SX.sym("x", 4), ca.SX.sym("th", 2)
    f = ca.Function("f", [x, th], [double.f_sx(x, th)])
    for s, t in zip(state, theta):
        derivative = np.asarray(f(s, t)).ravel()
        kappa = law.velocity(s[None, :2], t[None])[0]
        jac = law.jacobian(s[None, :2], t[None])[0]
        np.testing.assert_allclose(derivative[:2], s[2:])
        np.testing.assert_allclose(derivative[2:], jac @ s[2:] - 2.0 * (s[2:] - kappa), rtol=1e-12, atol=1e-12)


def test_velocity_converges_to_the_field_for_double_integrators():
    """(4.20)-(4.22): with V = |xi' - kappa|^2/2, V' = -k_v |xi' - kappa|^2 -> exponential decay."""
    law = ParameterizedFieldLaw(named_curve("quartic-small"))
    double = make_dynamics("double", law, kv=2.0)
    state = np.array([[1.5, 0.5, 0.0, 0.0], [-0.5, 2.0, 0.3, -0.4]])
    theta = np.tile([0.5, 0.5], (2, 1))
    error0 = np.linalg.norm(state[:, 2:] - law.velocity(state[:, :2], theta), axis=-1)
    for _ in range(20):
        state = double.step(state, theta, 0.1, 10, "rk4")
    error = np.linalg.norm(state[:, 2:] - law.velocity(state[:, :2], theta), axis=-1)
    np.testing.assert_allclose(error, error0 * np.exp(-2.0 * 2.0), rtol=1e-3)


def test_single_integrator_converges_to_the_curve():
    curve = named_curve("quartic-small")
    single = make_dynamics("single", ParameterizedFieldLaw(curve))
    state = np.array([[3.0, 1.0], [0.2, 0.1], [-1.0, 3.0]])
    theta = np.tile([0.5, 0.5], (3, 1))
    for _ in range(600):
        state = single.step(state, theta, 0.1, 1, "rk4")
    assert np.max(np.abs(curve.alpha(state))) < 1e-3


@pytest.mark.parametrize("kind", ["single", "double"])
def test_plant_integration_matches_scipy(kind):
    """The simulated plant (RK4, dt/10) against SciPy's adaptive RK45 at tight tolerances."""
    from scipy.integrate import solve_ivp

    law = ParameterizedFieldLaw(named_curve("quartic-small"))
    model = make_dynamics(kind, law, kv=2.0)
    state0 = model.initial_state(np.array([[1.8, 0.4], [-0.7, 1.9]]))
    theta = np.array([[0.6, 0.4], [-0.3, 0.9]])

    def rhs(_t, flat):
        state = flat.reshape(state0.shape)
        if kind == "single":
            return law.velocity(state, theta).ravel()
        kappa = law.velocity(state[:, :2], theta)
        jac = law.jacobian(state[:, :2], theta)
        accel = np.einsum("nij,nj->ni", jac, state[:, 2:]) - 2.0 * (state[:, 2:] - kappa)
        return np.c_[state[:, 2:], accel].ravel()

    reference = solve_ivp(rhs, (0, 2.0), state0.ravel(), rtol=1e-11, atol=1e-12).y[:, -1].reshape(state0.shape)
    state = state0
    for _ in range(20):
        state = model.step(state, theta, 0.1, 10, "rk4")
    np.testing.assert_allclose(state, reference, atol=1e-6)
