"""The quadrotor plant (2.1): equilibria, SO(3), free fall, rotor limits, and two second models
(Euler angles integrated by CVODES, and an independent NumPy plant)."""

import casadi as ca
import numpy as np
import numpy_quadrotor
import pytest
from pydantic import ValidationError

from curvetrack.codegen import Mapped
from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.quadrotor import (
    Quadrotor,
    QuadrotorParams,
    QuadState,
    apply_rotor_limits,
    euler_from_rotation,
    hover_state,
    mixer,
    rotation_from_euler,
    rotor_forces,
)

PARAMS = QuadrotorParams()


def run(plant, state, thrust, torque, seconds, dt=1e-3, force=(0.0, 0.0, 0.0)):
    """The symbolic plant's RK4 step (inputs as given, no limits), mapped, for ``seconds``."""
    step = Mapped(plant.step_function(dt))
    wrench = np.column_stack([thrust, torque])
    x = state.pack()
    for _ in range(int(round(seconds / dt))):
        (x,) = step(x, wrench, np.tile(np.asarray(force, dtype=float), 3))
    return QuadState.unpack(x)


def test_hover_is_an_equilibrium():
    plant = Quadrotor(PARAMS)
    start = hover_state(np.array([[0.0, 0.0, 1.0], [2.0, -1.0, 3.0]]), yaw=np.array([0.0, 1.3]))
    end = run(plant, start.copy(), np.full(2, PARAMS.mass * PARAMS.gravity), np.zeros((2, 3)), 2.0)
    np.testing.assert_allclose(end.position, start.position, atol=1e-12)
    np.testing.assert_allclose(end.velocity, 0.0, atol=1e-12)
    np.testing.assert_allclose(end.rotation, start.rotation, atol=1e-12)


def test_free_fall_matches_the_parabola():
    plant = Quadrotor(PARAMS)
    start = hover_state(np.array([[0.0, 0.0, 10.0]]))
    start.velocity[:] = [1.0, -0.5, 2.0]
    end = run(plant, start, np.zeros(1), np.zeros((1, 3)), 1.5)
    t = 1.5
    expected = np.array([1.0 * t, -0.5 * t, 10.0 + 2.0 * t - 0.5 * PARAMS.gravity * t**2])
    np.testing.assert_allclose(end.position[0], expected, atol=1e-10)


def test_rotation_matrix_stays_orthonormal_while_tumbling():
    rng = np.random.default_rng(3)
    plant = Quadrotor(PARAMS)
    state = hover_state(rng.uniform(-1, 1, (5, 3)), yaw=rng.uniform(-3, 3, 5))
    state.omega[:] = rng.normal(0, 3.0, (5, 3))
    torque = rng.normal(0, 0.05, (5, 3))
    end = run(plant, state, np.full(5, 20.0), torque, 5.0)
    gram = np.swapaxes(end.rotation, 1, 2) @ end.rotation
    np.testing.assert_allclose(gram, np.broadcast_to(np.eye(3), gram.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(end.rotation), 1.0, atol=1e-12)


def test_euler_angles_round_trip():
    rng = np.random.default_rng(0)
    angles = np.column_stack([rng.uniform(-1.5, 1.5, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3.1, 3.1, 50)])
    np.testing.assert_allclose(euler_from_rotation(rotation_from_euler(*angles.T)), angles, atol=1e-12)


def test_table_5_2_limits_agree_with_the_rotor_limit():
    """4 x 12.2 = 48.8 N >= 48 N, l x 12.2 = 4.05 N m >= 4, 2 x 12.2 x k_tau/b = 0.437 N m >= 0.425 (docs/explanation/readings.md)."""
    assert 4 * PARAMS.max_rotor_force == pytest.approx(48.8)
    assert PARAMS.arm * PARAMS.max_rotor_force == pytest.approx(4.05, abs=0.01)
    assert 2 * PARAMS.max_rotor_force * PARAMS.yaw_factor == pytest.approx(0.437, abs=0.001)


def test_rotor_mixing_inverts_and_clipping_recomputes_the_wrench():
    rng = np.random.default_rng(1)
    # Inside the rotor limits the mixer is inverted exactly.
    thrust, torque = np.array([22.0, 30.0]), np.array([[0.3, -0.2, 0.05], [-0.5, 0.4, -0.1]])
    forces = rotor_forces(thrust, torque, PARAMS)
    assert np.all((forces > 0) & (forces < PARAMS.max_rotor_force))
    applied_thrust, applied_torque, clipped = apply_rotor_limits(thrust, torque, PARAMS)
    np.testing.assert_allclose(applied_thrust, thrust, atol=1e-12)
    np.testing.assert_allclose(applied_torque, torque, atol=1e-12)
    # Outside, each rotor is clipped to [0, f_max] and T, tau are those of the clipped forces.
    thrust = rng.uniform(0, 60, 200)
    torque = rng.uniform(-6, 6, (200, 3)) * np.array([1, 1, 0.15])
    applied_thrust, applied_torque, clipped = apply_rotor_limits(thrust, torque, PARAMS)
    assert clipped.min() >= 0.0 and clipped.max() <= PARAMS.max_rotor_force
    wrench = clipped @ mixer(PARAMS).T
    np.testing.assert_allclose(applied_thrust, wrench[:, 0], atol=1e-12)
    np.testing.assert_allclose(applied_torque, wrench[:, 1:], atol=1e-12)
    # ... as the NumPy rotor limits of the tests compute them.
    independent = numpy_quadrotor.rotor_limits(thrust, torque, PARAMS)
    for ours, theirs in zip((applied_thrust, applied_torque, clipped), independent):
        np.testing.assert_allclose(ours, theirs, atol=1e-12)
    assert applied_thrust.max() <= 4 * PARAMS.max_rotor_force + 1e-9
    # A yaw demand larger than hover allows lifts the applied thrust: two rotors hit 0 N.
    hover_thrust = PARAMS.mass * PARAMS.gravity
    applied_thrust, applied_torque, clipped = apply_rotor_limits(np.array([hover_thrust]), np.array([[0, 0, 0.425]]), PARAMS)
    assert np.sum(clipped[0] == 0.0) == 2 and applied_torque[0, 2] < 0.425


def _euler_model(params: QuadrotorParams, thrust: float, torque, force):
    """A second, independent model: Euler angles eta with eta' = W_eta^-1 omega (Sec. 2.2),
    built symbolically in CasADi and integrated by CVODES."""
    x = ca.SX.sym("x", 12)  # position, velocity, (phi, theta, psi), omega
    phi, theta, psi = x[6], x[7], x[8]
    omega = x[9:12]
    cf, sf, ct, st, cp, sp = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.sin(theta), ca.cos(psi), ca.sin(psi)
    third_column = ca.vertcat(cp * st * cf + sp * sf, sp * st * cf - cp * sf, ct * cf)
    euler_matrix = ca.vertcat(ca.horzcat(1, 0, -st), ca.horzcat(0, cf, sf * ct), ca.horzcat(0, -sf, cf * ct))
    inertia = ca.diag(ca.DM(params.inertia))
    acceleration = -params.gravity * ca.DM([0, 0, 1]) + third_column * thrust / params.mass + ca.DM(force) / params.mass
    omega_dot = ca.solve(inertia, ca.DM(torque) - ca.cross(omega, ca.mtimes(inertia, omega)))
    rhs = ca.vertcat(x[3:6], acceleration, ca.solve(euler_matrix, omega), omega_dot)
    return ca.integrator("euler_model", "cvodes", {"x": x, "ode": rhs}, 0.0, 2.0, {"abstol": 1e-12, "reltol": 1e-12})


def test_plant_agrees_with_an_euler_angle_model_integrated_by_cvodes():
    thrust, torque, force = 23.0, [0.004, -0.003, 0.002], [0.5, -0.3, 0.2]
    start = QuadState(
        position=np.array([[0.1, -0.2, 1.0]]),
        velocity=np.array([[0.3, 0.1, -0.2]]),
        rotation=rotation_from_euler(np.array([0.1]), np.array([-0.05]), np.array([0.7])),
        omega=np.array([[0.2, -0.1, 0.3]]),
    )
    end = run(Quadrotor(PARAMS), start, np.array([thrust]), np.array([torque]), 2.0, force=force)
    x0 = np.concatenate([start.position[0], start.velocity[0], [0.1, -0.05, 0.7], start.omega[0]])
    reference = np.asarray(_euler_model(PARAMS, thrust, torque, force)(x0=x0)["xf"]).ravel()
    np.testing.assert_allclose(end.position[0], reference[0:3], atol=1e-8)
    np.testing.assert_allclose(end.velocity[0], reference[3:6], atol=1e-8)
    np.testing.assert_allclose(euler_from_rotation(end.rotation)[0], reference[6:9], atol=1e-8)
    np.testing.assert_allclose(end.omega[0], reference[9:12], atol=1e-8)
    # The NumPy plant of the tests, integrated alike, agrees with both.
    state = start.copy()
    for k in range(2000):
        state = numpy_quadrotor.step(PARAMS, state, np.array([thrust]), np.array([torque]), lambda t: np.array(force),
                                     k * 1e-3, 1e-3)
    np.testing.assert_allclose(state.position, end.position, atol=1e-12)
    np.testing.assert_allclose(state.rotation, end.rotation, atol=1e-12)


def test_a_plant_period_equals_the_numpy_plant_with_the_limits_exercised():
    """One controller period of the symbolic plant (thrust polynomial, Table 5.2, rotor limits,
    RK4 at each step), mapped over six vehicles, against the NumPy plant stepped one by one."""
    rng = np.random.default_rng(0)
    params = QuadrotorParams().scaled(1.2, 1.2)
    plant, n, dt, t = Quadrotor(params), 6, 1e-3, 0.25
    state = hover_state(rng.normal(0, 1, (n, 3)), rng.uniform(-3, 3, n))
    state.velocity, state.omega = rng.normal(0, 1, (n, 3)), rng.normal(0, 2, (n, 3))
    thrust, rate, acceleration = rng.uniform(5, 60, n), rng.normal(0, 50, n), rng.normal(0, 500, n)
    torque = rng.normal(0, 1, (n, 3)) * np.array([1, 1, 0.1])
    thrust[:3], rate[:3], acceleration[:3], torque[:3] = 22.0, 0.0, 0.0, 0.01  # three inside the limits
    disturbance = ForceDisturbance([ForcePulse("x", "sin", 4.0, 1.0, 0.0, 1.0),
                                    ForcePulse("z", "constant", 2.0, 0.0, 0.0, 0.3)])
    reference, positions, saturated, first = numpy_quadrotor.period(params, state.copy(), thrust, rate, acceleration,
                                                                    torque, disturbance, t, dt, 10)
    period = plant.period(state, thrust, rate, acceleration, torque, disturbance.at(t + np.arange(21) * dt / 2), dt, 10)
    assert saturated.any() and not saturated.all()  # the limits are exercised
    np.testing.assert_allclose(period.positions, positions, atol=1e-12)
    np.testing.assert_allclose(period.state.rotation, reference.rotation, atol=1e-12)
    np.testing.assert_allclose(period.state.omega, reference.omega, atol=1e-11)
    np.testing.assert_array_equal(period.saturated, saturated.sum(axis=0))
    np.testing.assert_allclose(period.thrust, first[0], atol=1e-12)
    np.testing.assert_allclose(period.torque, first[1], atol=1e-12)


def test_parameters_are_validated_where_they_are_declared():
    with pytest.raises(ValidationError, match="mass"):
        QuadrotorParams(mass=-1.0)
    with pytest.raises(ValidationError, match="thrust_limits"):
        QuadrotorParams(thrust_limits=(48.0, 1.0))
    heavier = PARAMS.scaled(1.2, 1.5)
    assert heavier.mass == pytest.approx(2.688) and heavier.inertia[2] == pytest.approx(0.09225)


def test_disturbance_pulses_follow_the_tables():
    b = ForceDisturbance([ForcePulse("x", "sin", 4.0, 1.0, 20.0, 50.0), ForcePulse("z", "constant", -2.0, 0.0, 1.0, 2.0)])
    np.testing.assert_allclose(b(20.0), 0.0)  # start < t <= end
    np.testing.assert_allclose(b(20.25), [4.0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(b(50.0), [4 * np.sin(2 * np.pi * 50.0), 0, 0], atol=1e-12)
    np.testing.assert_allclose(b(1.5), [0, 0, -2.0])
    np.testing.assert_allclose(b.rate(20.5), [-8 * np.pi, 0, 0], atol=1e-9)
    assert b.bound() == 4.0
