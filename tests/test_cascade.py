"""The cascade of Ch. 3: 3-D curves, the modulated field, the backstepping controller, the loop."""

import numpy as np
import pytest

from curvetrack.controllers.backstepping import (
    GAINS_5_1,
    GAINS_5_4,
    IntegralBackstepping,
    ReferenceJet,
)
from curvetrack.curves.expr import ExpressionError
from curvetrack.curves.spatial import space_curve_from_expressions
from curvetrack.curves.trajectory import FIGURE_EIGHT, reference_from_expressions
from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.quadrotor import Quadrotor, QuadrotorParams
from curvetrack.fields.cascade import FieldSettings, ModulatedField
from curvetrack.fields.modulation import (
    ModulationSettings,
    collision_distance,
    emergency_stop,
    modulate,
)
from curvetrack.fields.spatial import (
    competitive_projection,
    feedforward,
    field_terms,
    saturate,
)
from curvetrack.sim.cascade import CascadeConfig, FieldGuidance, simulate_cascade

# Sec. 5.1.2, first curve (5.2)-(5.3).
ALPHA1 = "0.3*(x - 0.04*t)**4 - 0.03*(x - 0.04*t)**2*y**2 + 0.3*y**4 - 1"
ALPHA2 = "z + 0.5*(y**2 + (x - 0.04*t)**2) - 1"
CURVE = space_curve_from_expressions(ALPHA1, ALPHA2)
PARAMS = QuadrotorParams()


# -- curves ------------------------------------------------------------------------------------


def test_space_curve_values_and_exact_derivatives():
    rng = np.random.default_rng(0)
    points, t = rng.uniform(-2, 2, (20, 3)), 3.7
    values = CURVE.evaluate(points, t)
    x, y, z = points.T
    u = x - 0.04 * t
    np.testing.assert_allclose(values.alpha[:, 0], 0.3 * u**4 - 0.03 * u**2 * y**2 + 0.3 * y**4 - 1, atol=1e-12)
    np.testing.assert_allclose(values.alpha[:, 1], z + 0.5 * (y**2 + u**2) - 1, atol=1e-12)
    h = 1e-6
    for k in range(3):
        step = np.zeros(3)
        step[k] = h
        numeric = (CURVE.evaluate(points + step, t).alpha - CURVE.evaluate(points - step, t).alpha) / (2 * h)
        np.testing.assert_allclose(values.gradient[:, :, k], numeric, atol=1e-7)
    numeric_t = (CURVE.evaluate(points, t + h).alpha - CURVE.evaluate(points, t - h).alpha) / (2 * h)
    np.testing.assert_allclose(values.dalpha_dt, numeric_t, atol=1e-7)
    assert CURVE.sigma == 1.0
    np.testing.assert_allclose(CURVE.height(points[:, :2], t), 1 - 0.5 * (y**2 + u**2), atol=1e-12)


@pytest.mark.parametrize(
    "alpha1, alpha2, message",
    [
        ("x**2 + y**2 + z - 1", "z", "must not depend on z"),
        ("x**2 + y**2 - 1", "z**2 - x", "constant sigma"),
        ("x**2 + y**2 - 1", "x*z", "constant sigma"),
        ("x**2 + y**2 - 1", "x + y", "non-zero"),
        ("x**2 + y**2 - 1", "__import__('os')", "refused"),
    ],
)
def test_curves_outside_section_3_1_are_refused(alpha1, alpha2, message):
    with pytest.raises(ExpressionError, match=message):
        space_curve_from_expressions(alpha1, alpha2)


def test_figure_eight_reference_derivatives_are_exact():
    reference = reference_from_expressions(**FIGURE_EIGHT)
    w = np.pi / 40
    for t in (0.0, 7.3, 33.0):
        position, yaw = reference.evaluate(t)
        for order in range(5):
            # d^n/dt^n cos(w t) = w^n cos(w t + n pi / 2)
            expected = [0.5 * w**order * np.cos(w * t + order * np.pi / 2),
                        0.5 * (2 * w) ** order * np.sin(2 * w * t + order * np.pi / 2),
                        (2.0 if order == 0 else 0.0) - 0.5 * w**order * np.cos(w * t + order * np.pi / 2)]
            np.testing.assert_allclose(position[order], expected, atol=1e-12)
        np.testing.assert_allclose(yaw[0], np.arctan2(position[1][1], position[1][0]), atol=1e-12)
        h = 1e-5
        rate = (reference.evaluate(t + h)[1][0] - reference.evaluate(t - h)[1][0]) / (2 * h)
        np.testing.assert_allclose(yaw[1], rate, rtol=1e-6)


# -- field -------------------------------------------------------------------------------------


def test_competitive_projection_removes_only_the_competing_component():
    rng = np.random.default_rng(1)
    q, other = rng.normal(size=(500, 3)), rng.normal(size=(500, 3))
    out = competitive_projection(q, other)
    competing = np.einsum("ij,ij->i", q, other) < 0
    np.testing.assert_allclose(out[~competing], q[~competing])
    np.testing.assert_allclose(np.einsum("ij,ij->i", out[competing], other[competing]), 0.0, atol=1e-12)


def test_feedforward_solves_M_p_equals_minus_a():
    rng = np.random.default_rng(2)
    gradient, dt = rng.normal(size=(200, 2, 3)), rng.normal(size=(200, 2))
    p = feedforward(gradient, dt)
    M = np.concatenate([gradient, np.cross(gradient[:, 0], gradient[:, 1])[:, None, :]], axis=1)
    a = np.column_stack([dt, np.zeros(200)])
    np.testing.assert_allclose(p, -np.linalg.solve(M, a[..., None])[..., 0], atol=1e-9)
    singular = np.zeros((1, 2, 3))
    singular[0, 1, 2] = 1.0  # grad alpha1 = 0: a singular point
    np.testing.assert_allclose(feedforward(singular, np.ones((1, 2))), 0.0)


def test_unmodulated_field_decreases_V_at_random_points():
    """Theorem 3.1: V = a1^2 + a2^2 has V' <= 0 along u (3.5) with all modulation functions 1."""
    rng = np.random.default_rng(4)
    points, t = rng.uniform(-3, 3, (2000, 3)), 12.0
    terms = field_terms(CURVE, points, t)
    u = terms.convergence1 + terms.convergence2 + terms.circulation + terms.feedforward
    s = terms.surfaces
    v_dot = 2 * np.einsum("nk,nk->n", s.alpha, np.einsum("nkj,nj->nk", s.gradient, u) + s.dalpha_dt)
    assert np.all(v_dot <= 1e-9 * (1 + np.abs(s.alpha).sum(axis=1) ** 4))
    # the circulation term is tangent to both surfaces
    np.testing.assert_allclose(np.einsum("nkj,nj->nk", s.gradient, terms.circulation), 0.0, atol=1e-9)


def test_single_integrator_converges_to_the_moving_curve():
    """Theorem 3.1 on (3.1) with saturation (3.15): V decays towards 0 while the curve moves."""
    law = ModulatedField(CURVE, FieldSettings(v_max=0.4, avoidance=False))
    position, dt = np.array([[2.5, 1.0, 1.5]]), 0.01
    values = []
    for k in range(3000):
        position = position + dt * law.command(position, k * dt).velocity
        values.append(CURVE.W(position, (k + 1) * dt))
    assert values[-1] < 1e-3 * values[0] and values[-1] < 5e-3
    assert np.all(np.diff(values[:500]) <= 1e-9)  # monotone while far away (pure convergence)


def test_collision_and_emergency_functions():
    s = ModulationSettings(augmented_radius=0.6, range=1.4, epsilon=0.1)
    d = np.array([0.5, 1.2, 1.25, 1.3, 1.35, 1.4, 2.0])
    np.testing.assert_allclose(collision_distance(d, s), [0, 0, 0, 0, (1.35**2 - 1.69) / (1.96 - 1.69), 1.0, (4 - 1.69) / 0.27])
    np.testing.assert_allclose(emergency_stop(d, s), [0, 0, (1.25**2 - 1.44) / (1.69 - 1.44), 1.0, 1, 1, 1])


def test_priorities_follow_definition_3_7():
    """Robot 1 is farther from alpha1 = 0 and behind robot 0 along the tangent: it yields both."""
    s = ModulationSettings(augmented_radius=0.6, range=1.4, epsilon=0.1)
    positions = np.array([[0.0, 0.0, 0.0], [-1.32, 0.0, 0.0]])
    alpha = np.array([[0.1, 0.0], [0.5, 0.0]])
    tangent = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    m = modulate(positions, alpha, tangent, s)
    delta = (1.32**2 - 1.3**2) / (1.4**2 - 1.3**2)
    np.testing.assert_allclose(m.mu, [1.0, delta])
    np.testing.assert_allclose(m.varrho, [1.0, delta])
    np.testing.assert_allclose(m.lam, [1.0, delta])  # equal |alpha2|: the smaller index (0) has priority
    np.testing.assert_allclose(m.iota, [1.0, 1.0])
    # inside 2 r~ the emergency stop halts convergence and feedforward of both, not circulation
    m = modulate(positions * 0.9, alpha, tangent, s)
    np.testing.assert_allclose(m.iota, [0.0, 0.0])
    np.testing.assert_allclose(m.mu, [0.0, 0.0])
    np.testing.assert_allclose(m.varrho, [1.0, 0.0])


def test_saturation():
    u = np.array([[3.0, 4.0, 0.0], [0.1, 0.0, 0.0]])
    np.testing.assert_allclose(saturate(u, 0.4), [[0.24, 0.32, 0.0], [0.1, 0.0, 0.0]])


# -- controller and loop -----------------------------------------------------------------------


class HoldPoint:
    """A fixed reference (position, yaw) for every vehicle."""

    refreshed = False

    def __init__(self, point, yaw=0.0):
        self.point, self.yaw = np.atleast_2d(point), yaw

    def update(self, t, state):
        return None

    def reference(self, t):
        n = len(self.point)
        z3, z = np.zeros((n, 3)), np.zeros(n)
        return ReferenceJet(self.point, z3, z3, z3, z3, np.full(n, self.yaw), z, z)


def hold(start, point, seconds, gains=GAINS_5_1, disturbance=ForceDisturbance(), acceleration="model", yaw=0.0,
         plant=PARAMS):
    config = CascadeConfig(
        plant=Quadrotor(plant), controller=IntegralBackstepping(gains.replace(acceleration=acceleration), PARAMS),
        guidance=HoldPoint(point, yaw), initial_positions=np.atleast_2d(start), duration=seconds, disturbance=disturbance,
    )
    return simulate_cascade(config)


def test_backstepping_error_vanishes_without_disturbance():
    trace = hold([0.5, 0.5, 1.0], [0.7, 0.4, 1.2], 12.0, yaw=0.8)
    error = np.linalg.norm(trace.position[:, 0] - trace.reference_position[:, 0], axis=1)
    assert error[-1] < 2e-3 and error[-1] < 0.01 * error[0]
    assert abs(trace.euler[-1, 0, 2] - 0.8) < 1e-3


def test_backstepping_yaw_transient_of_a_quarter_turn_settles():
    """With torque and rotor limits a pi/2 yaw step saturates; the anti-windup keeps it from spinning."""
    trace = hold([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 6.0, yaw=np.pi / 2)
    assert abs(trace.euler[-1, 0, 2] - np.pi / 2) < 1e-2
    assert np.max(trace.euler[:, 0, 2]) < np.pi / 2 + 0.5


def test_integral_action_removes_the_steady_error_of_a_constant_force():
    push = ForceDisturbance([ForcePulse("x", "constant", 2.0, 0.0, 0.0, 100.0), ForcePulse("z", "constant", -3.0, 0.0, 0.0, 100.0)])
    trace = hold([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 15.0, gains=GAINS_5_1.replace(robust=False), disturbance=push)
    error = trace.position[:, 0] - trace.reference_position[:, 0]
    assert np.abs(error).max() > 0.02  # the push does move it ...
    assert np.linalg.norm(error[-1]) < 2e-3  # ... and the integral brings it back


@pytest.mark.parametrize("acceleration, factor", [("measured", 3.0), ("model", 1.0)])
def test_gamma_reduces_the_error_under_table_5_3_disturbances(acceleration, factor):
    """4 sin(2 pi t) N on x and y: the robust law (3.66) lowers the RMS error (clearly so when the
    controller's accelerations include b, Remark 3.2; not worse with the nominal model)."""
    shake = ForceDisturbance([ForcePulse("x", "sin", 4.0, 1.0, 0.0, 100.0), ForcePulse("y", "sin", 4.0, 1.0, 0.0, 100.0)])
    rms = {}
    for robust in (True, False):
        trace = hold([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], 6.0, gains=GAINS_5_1.replace(robust=robust),
                     disturbance=shake, acceleration=acceleration)
        error = (trace.position[:, 0] - trace.reference_position[:, 0])[trace.t >= 2.0]
        rms[robust] = np.sqrt(np.mean(np.sum(error**2, axis=1)))
    assert rms[True] * factor < rms[False] * 1.05, rms


def test_one_quadrotor_converges_to_the_moving_curve():
    law = ModulatedField(CURVE, FieldSettings(v_max=0.4))
    config = CascadeConfig(
        plant=Quadrotor(PARAMS), controller=IntegralBackstepping(GAINS_5_4, PARAMS),
        guidance=FieldGuidance(law, 1), initial_positions=np.array([[2.0, 0.5, 1.0]]), duration=20.0, curve=CURVE,
    )
    trace = simulate_cascade(config)
    assert trace.W[-1] < 0.02 and trace.W[-1] < 1e-3 * trace.W[0]
    speed = np.linalg.norm(trace.velocity[-200:, 0], axis=1)
    assert speed.mean() > 0.25  # it circulates, at about v_max


def test_two_quadrotors_meet_on_the_curve_without_colliding():
    """Both start inside 2 r~ + eps of each other near the curve; the priorities separate them."""
    law = ModulatedField(CURVE, FieldSettings(v_max=0.4))
    start = np.array([[1.35, 0.0, 0.1], [1.25, 0.8, 0.0]])
    config = CascadeConfig(
        plant=Quadrotor(PARAMS), controller=IntegralBackstepping(GAINS_5_4, PARAMS),
        guidance=FieldGuidance(law, 2), initial_positions=start, duration=15.0, curve=CURVE, radius=0.3,
    )
    trace = simulate_cascade(config)
    assert not trace.collision_pairs
    assert trace.min_pair_distance.min() > 0.6
    assert trace.min_pair_distance[-1] > 1.2  # they end apart, beyond the emergency distance
    assert trace.W[-1] < 0.05


def test_a_non_finite_reference_never_reaches_the_controller():
    class Flaky(HoldPoint):
        def reference(self, t):
            jet = super().reference(t)
            return jet._replace(position=jet.position * np.nan) if 0.5 <= t < 1.0 else jet

    config = CascadeConfig(
        plant=Quadrotor(PARAMS), controller=IntegralBackstepping(GAINS_5_1, PARAMS),
        guidance=Flaky([0.0, 0.0, 1.0]), initial_positions=np.array([[0.0, 0.0, 1.0]]), duration=2.0,
    )
    trace = simulate_cascade(config)
    assert trace.reference_fallbacks == 50 and trace.controller_fallbacks == 0
    assert np.all(np.isfinite(trace.position)) and np.abs(trace.position[:, 0] - [0, 0, 1]).max() < 1e-6


def test_a_lost_vehicle_stops_the_run_and_keeps_the_finished_samples():
    """An absurd force (1e308 N from t = 1 s: the largest pulse a scenario accepts, 1e9 N, scaled
    by 1e299) makes the state overflow; the run stops in that period with every finished sample
    kept and the time reported."""
    blast = ForceDisturbance([ForcePulse("z", "constant", 1e9, 0.0, 1.0, 100.0)], scale=1e299)
    config = CascadeConfig(
        plant=Quadrotor(PARAMS), controller=IntegralBackstepping(GAINS_5_1, PARAMS),
        guidance=HoldPoint([0.0, 0.0, 1.0]), initial_positions=np.array([[0.0, 0.0, 1.0]]), duration=5.0,
        disturbance=blast,
    )
    with np.errstate(all="ignore"):
        trace = simulate_cascade(config)
    assert trace.diverged_at is not None and 1.0 <= trace.diverged_at < 1.1
    assert len(trace.t) == int(round(trace.diverged_at * 100)) + 1
    assert np.all(np.isfinite(trace.position))


def test_closed_loop_error_dynamics_are_those_of_the_derivation():
    """The re-derived steps, checked against the chain rule: at random states, with the control
    applied continuously to the nominal plant (b = 0, no limits), the errors obey
        E1' = -k1 E1 + z1,  z1' = -E1 - k2 z1 - kX X + z2/m + gamma/m,
        z2' = -z1/m - k3 z2 + z3,  z3' = -z2 - k4 z3,  E_psi' = -k5 E_psi + z4,
        z4' = -E_psi - k6 z4 - k_psi X_psi,
    i.e. V4' = -E1'k1E1 - z1'k2z1 - z2'k3z2 - z3'k4z3 + z1'gamma/m (3.43) and (3.56)."""
    from curvetrack.controllers.backstepping import ControllerState
    from curvetrack.dynamics.quadrotor import QuadState, rotation_from_euler, skew

    rng = np.random.default_rng(11)
    free = PARAMS.replace(torque_limits=(1e9, 1e9, 1e9), thrust_limits=(1e-9, 1e9))
    n = 6
    gains = GAINS_5_4.replace(robust=True, varsigma=3.0, anti_windup=False)
    controller = IntegralBackstepping(gains, free)
    m, inertia = free.mass, np.asarray(free.inertia)
    coefficients = rng.normal(0, 0.3, (5, n, 3))  # xi_r(t) = sum_k c_k t^k / k!
    yaw_coefficients = rng.normal(0, 0.3, (3, n))

    def reference(t):
        fact = [1, 1, 2, 6, 24]
        jets = [sum(coefficients[k + d] * t**k / fact[k] for k in range(5 - d)) for d in range(5)]
        yaw = [sum(yaw_coefficients[k + d] * t**k / fact[k] for k in range(3 - d)) for d in range(3)]
        return ReferenceJet(*jets, *yaw)

    def unpack(vector):
        p, v, r, w, thrust, rate, x_xi, x_psi = np.split(vector, [3, 6, 15, 18, 19, 20, 23], axis=1)
        return (QuadState(p, v, r.reshape(n, 3, 3), w),
                ControllerState(x_xi, x_psi[:, 0], thrust[:, 0], rate[:, 0]))

    state = QuadState(rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.3, (n, 3)),
                      rotation_from_euler(*rng.uniform(-0.4, 0.4, (3, n))), rng.normal(0, 0.3, (n, 3)))
    memory = ControllerState(rng.normal(0, 0.05, (n, 3)), rng.normal(0, 0.05, n), rng.uniform(18, 26, n),
                             rng.normal(0, 1.0, n))
    t0 = 0.7
    out = controller.compute(state, reference(t0), memory)
    # The closed-loop vector field at t0: omega' follows (p'_d, q'_d, r'_d) exactly when tau is not limited.
    omega_dot = (out.torque - np.cross(state.omega, state.omega * inertia)) / inertia
    derivative = np.concatenate([
        state.velocity,
        state.rotation[:, :, 2] * (memory.thrust / m)[:, None] - free.gravity * np.array([0, 0, 1.0]),
        (state.rotation @ skew(state.omega)).reshape(n, 9),
        omega_dot, memory.thrust_rate[:, None], out.thrust_acceleration[:, None], out.z1, out.z4[:, None],
    ], axis=1)
    vector = np.concatenate([state.position, state.velocity, state.rotation.reshape(n, 9), state.omega,
                             memory.thrust[:, None], memory.thrust_rate[:, None], memory.x_xi, memory.x_psi[:, None]],
                            axis=1)
    h = 1e-6
    ahead = controller.compute(*unpack(vector + h * derivative)[:1], reference(t0 + h), unpack(vector + h * derivative)[1])
    behind = controller.compute(*unpack(vector - h * derivative)[:1], reference(t0 - h), unpack(vector - h * derivative)[1])

    def rate(name):
        return (getattr(ahead, name) - getattr(behind, name)) / (2 * h)

    k1, k2, kx, k3, k4 = (np.asarray(v) for v in (gains.k1, gains.k2, gains.k_xi, gains.k3, gains.k4))
    gamma = -gains.zeta * np.tanh(gains.varsigma * out.z1)
    tol = dict(rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(rate("position_error"), -k1 * out.position_error + out.z1, **tol)
    np.testing.assert_allclose(rate("z1"), -out.position_error - k2 * out.z1 - kx * memory.x_xi + out.z2 / m + gamma / m, **tol)
    np.testing.assert_allclose(rate("z2"), -out.z1 / m - k3 * out.z2 + out.z3, **tol)
    np.testing.assert_allclose(rate("z3"), -out.z2 - k4 * out.z3, **tol)
    np.testing.assert_allclose(rate("yaw_error"), -gains.k5 * out.yaw_error + out.z4, **tol)
    np.testing.assert_allclose(rate("z4"), -out.yaw_error - gains.k6 * out.z4 - gains.k_psi * memory.x_psi, **tol)


def test_the_drawing_paths_give_the_curves_own_alphas():
    """SpaceCurve.alphas (alpha1 and alpha2 alone, and alpha1 alone for the grid that drawing
    contours) against SpaceCurve.evaluate (with the gradients) on random points and times, and
    curve_points' lines on alpha2 = 0 with alpha1 near 0 along them."""
    from curvetrack.curves.spatial import curve_points, space_curve_from_expressions

    curve = space_curve_from_expressions("x**2 + 0.5*y**2 - 4 + 0.2*sin(t)", "z - 0.3*x*y - cos(t)")
    rng = np.random.default_rng(4)
    points = rng.uniform(-3, 3, (500, 3))
    for t in (0.0, 1.3, 7.0):
        full = curve.evaluate(points, t).alpha
        assert np.array_equal(curve.alphas(points, t), full)
        assert np.array_equal(curve.alphas(points, t, first_only=True)[:, 0], full[:, 0])
        lines = curve_points(curve, t, (-4.0, 4.0, -4.0, 4.0), resolution=200)
        assert len(lines) == 1
        on = curve.evaluate(lines[0], t).alpha
        assert np.abs(on[:, 1]).max() < 1e-12 and np.abs(on[:, 0]).max() < 0.01


def test_disturbances_evaluated_in_windows_are_those_of_each_period():
    """The loop evaluates b(t) and the estimates for many periods at once (_CascadeRun.disturbances):
    the same bits as one evaluation per field period, also with pulses overlapping on one axis."""
    from dataclasses import replace as replaced

    from curvetrack.experiments.cascade import build_cascade_config
    from curvetrack.scenario.load import load_scenario
    from curvetrack.sim.cascade import _CascadeRun

    rng = np.random.default_rng(7)
    pulses = [ForcePulse(axis=str(rng.choice(["x", "y", "z"])), shape=str(rng.choice(["sin", "constant"])),
                         amplitude=float(rng.normal()), frequency=float(rng.uniform(0, 3)),
                         start=float(start), end=float(start + rng.uniform(0.5, 4)))
              for start in rng.uniform(0, 8, 12)]
    config = build_cascade_config(load_scenario("scenarios/quad-4.toml", ["duration=10.0"]))
    config = replaced(config, disturbance=ForceDisturbance(pulses))
    run = _CascadeRun(config, None)
    run.WINDOW = 37  # windows that end inside a field period's span, and at the end of the run
    chunk, active = config.rates.field_periods, 0
    assert config.controller.gains.acceleration == "measured"  # the estimates hold b and its rate
    for k in range(0, config.periods, chunk):
        count = min(chunk, config.periods - k)
        forces, estimates = run.disturbances(k, count)
        times = (k + np.arange(count)) * run.dt_control
        direct = config.disturbance.at((times[:, None] + run.offsets[None, :]).ravel()).reshape(count, -1)
        assert forces.tobytes() == direct.tobytes()
        assert estimates.tobytes() == run.estimates(times).tobytes()
        active += bool(np.any(estimates[:, 3:] != 0))
    assert active > 10


def test_the_neighbour_search_is_loaded_before_the_loop(loaded_by):
    """More than DENSE_PAIRS vehicles need SciPy's k-d tree: imported when the run is set up, not
    in its first field period (whose time is the loop's: a third of a second)."""
    setup = ("from curvetrack.experiments.cascade import build_cascade_config\n"
             "from curvetrack.scenario.load import load_scenario\n"
             "from curvetrack.sim.cascade import _CascadeRun\n"
             "s = load_scenario('scenarios/quad-8.toml', ['robots.positions=[]', 'robots.count=20', 'duration=0.1',\n"
             "                  'robots.start_box=[-4.0,4.0,-4.0,4.0,0.5,1.5]'])\n"
             "config = build_cascade_config(s)")
    assert loaded_by(setup, "_CascadeRun(config, None)", "scipy.spatial") == (False, True)
