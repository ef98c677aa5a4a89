"""Unicycles (docs/explanation/unicycles.md), held against truth: the mapping against its
definition (the point ahead moves as kappa says while no limit clips), the exact hold against a
fine integration, the limits over many random states, the two OCP backends against each other on
the unicycle model, runs whose every sub-step keeps the limits, and the controller's input checks."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from curvetrack.curves.planar import curve_from_expression
from curvetrack.dmpc.blocks import compose
from curvetrack.dmpc.controller import DmpcController
from curvetrack.dynamics.planar import UnicycleLimits, make_dynamics
from curvetrack.experiments.runner import run_scenario
from curvetrack.fields.planar import ParameterizedFieldLaw
from curvetrack.mpc.backends import IpoptBackend
from curvetrack.mpc.fast import FastBackend
from curvetrack.mpc.problem import build_local_problem
from curvetrack.scenario.load import load_scenario

UNICYCLES, FIXED_WING = "scenarios/dmpc-unicycles.toml", "scenarios/dmpc-fixed-wing.toml"


def _plant(**limits):
    law = ParameterizedFieldLaw(curve_from_expression("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1"))
    return make_dynamics("unicycle", law, limits=UnicycleLimits(**limits))


def test_the_point_ahead_moves_as_the_law_says_within_the_limits():
    plant = _plant(max_speed=50.0, max_turn_rate=1e3, look_ahead=0.1)
    rng = np.random.default_rng(1)
    states = np.column_stack([rng.uniform(-2, 2, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    theta = rng.uniform(-1, 1, (200, 2))
    x, th = ca.SX.sym("x", 3), ca.SX.sym("th", 2)
    f = ca.Function("f", [x, th], [plant.f_sx(x, th)]).map(200)
    rates = np.asarray(f(states.T, theta.T)).T  # (x', y', psi')
    l, psi = 0.1, states[:, 2]
    moving = rates[:, :2] + l * rates[:, 2:3] * np.column_stack([-np.sin(psi), np.cos(psi)])
    kappa = plant.command(states, theta)
    forward = plant.controls(states, kappa)[:, 0] > 1e-9  # reversing is clipped to 0 (min_speed)
    assert forward.sum() > 50
    assert np.allclose(moving[forward], kappa[forward], atol=1e-12)


def test_the_limits_hold_for_any_state_and_theta():
    plant = _plant(max_speed=0.8, min_speed=0.3, max_turn_rate=1.5, look_ahead=0.2)
    rng = np.random.default_rng(2)
    states = np.column_stack([rng.uniform(-5, 5, (5000, 2)), rng.uniform(-10, 10, 5000)])
    controls = plant.controls(states, plant.command(states, rng.uniform(-1, 1, (5000, 2))))
    assert np.all((controls[:, 0] >= 0.3) & (controls[:, 0] <= 0.8)) and np.all(np.abs(controls[:, 1]) <= 1.5)
    assert np.isclose(controls[:, 0].min(), 0.3) and np.isclose(np.abs(controls[:, 1]).max(), 1.5)  # they bind


def test_the_hold_is_the_exact_arc():
    plant = _plant()
    rng = np.random.default_rng(3)
    states = np.column_stack([rng.uniform(-2, 2, (20, 2)), rng.uniform(-np.pi, np.pi, 20)])
    command = rng.uniform(-1, 1, (20, 2))
    h = 0.05
    exact = plant.hold(states, command, h)
    v, omega = plant.controls(states, command).T
    x = states.copy()
    steps = 20000
    for _ in range(steps):  # the same (v, omega) held, integrated finely (midpoint)
        mid = x[:, 2] + 0.5 * omega * h / steps
        x = x + h / steps * np.column_stack([v * np.cos(mid), v * np.sin(mid), omega])
    assert np.allclose(exact, x, atol=1e-9)


@pytest.mark.parametrize("scheme", ["exponential", "set"])
def test_the_fast_cost_is_the_casadi_cost_on_the_unicycle_model(scheme):
    blocks = compose(load_scenario(UNICYCLES, [f"mpc.avoidance={scheme}", "robots.count=3"]))
    problem = build_local_problem(blocks.plant, blocks.ocp, 2)
    rng = np.random.default_rng(4)
    x0 = np.array([[0.2, 0.1, 0.3], [0.6, 0.5, -1.0], [-0.2, 0.7, 2.0]])
    params = np.concatenate([x0.ravel(), 0.1 * rng.normal(size=6), 0.2 * rng.normal(size=6)])[None]
    theta = rng.uniform(-1, 1, (6, 6))
    fast_cost = FastBackend().evaluate(problem, np.repeat(params, 6, axis=0), theta)[0]
    f = problem.cost_function()
    assert np.allclose(fast_cost, [float(f(t, params[0])) for t in theta], rtol=1e-12, atol=1e-12)


def test_ipopt_and_fast_agree_on_the_unicycle_model():
    """Where the limits do not bind at the optimum (robots facing where the law sends them), both
    converge to the same theta; where they bind, the model is only piecewise smooth and both may
    stop at their iteration limits (docs/explanation/unicycles.md)."""
    blocks = compose(load_scenario(UNICYCLES, ["mpc.avoidance=set", "robots.count=3"]))
    problem = build_local_problem(blocks.plant, blocks.ocp, 2)
    positions = np.array([[0.6, 0.1], [1.1, 0.6], [0.2, 1.0]])
    kappa = blocks.plant.law.velocity(positions, np.tile([0.5, 0.5], (3, 1)))
    x0 = np.column_stack([positions, np.arctan2(kappa[:, 1], kappa[:, 0])])
    rng = np.random.default_rng(4)
    params = np.concatenate([x0.ravel(), 0.1 * rng.normal(size=6), 0.2 * rng.normal(size=6)])[None]
    start = np.full((1, 6), 0.3)
    reference, fast = IpoptBackend().solve(problem, params, start), FastBackend().solve(problem, params, start)
    assert reference.success[0] and fast.success[0]
    assert np.allclose(reference.theta, fast.theta, atol=1e-6)


def test_unicycles_keep_their_limits_at_every_sub_step():
    result = run_scenario(load_scenario(UNICYCLES, ["duration=8.0"]))
    m = result.metrics
    assert m.collisions == 0 and m.solver_failures <= 0.01 * m.solves  # kinks of the limits: a few stop at max_iter
    assert 0.0 <= m.speed_min and m.speed_max <= 1.0 + 1e-12 and m.turn_rate_max <= 4.0 + 1e-12
    heading = result.arrays["heading"]
    assert heading.shape == result.arrays["position"].shape[:2]
    step = np.diff(heading, axis=0)
    assert np.all(np.abs(step) <= 4.0 * 0.1 + 1e-9)  # |psi'| <= max_turn_rate over each cycle


def test_fixed_wing_aircraft_never_fly_below_their_minimum_speed():
    result = run_scenario(load_scenario(FIXED_WING, ["duration=8.0"]))
    m = result.metrics
    assert m.speed_min >= 0.5 - 1e-12 and m.speed_max <= 1.0 + 1e-12 and m.turn_rate_max <= 1.0 + 1e-12
    assert m.solver_failures <= 0.01 * m.solves
    speeds = np.linalg.norm(result.arrays["velocity"][1:], axis=2)
    assert np.all(speeds >= 0.5 - 1e-9)


def test_the_controller_names_the_shape_it_expects():
    controller = DmpcController.from_scenario(load_scenario(UNICYCLES, ["robots.count=3", "duration=1.0"]))
    poses = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 1.0], [-2.0, 0.0, 2.0]])
    with pytest.raises(ValueError, match=r"poses \(N, 3\) \[x, y, heading\] with N = 3 robots, got an array of shape "
                                         r"\(3, 2\)"):
        controller.step(poses[:, :2])
    with pytest.raises(ValueError, match="not finite"):
        controller.step(np.where(np.eye(3, dtype=bool), np.nan, poses))
    with pytest.raises(ValueError, match=r"got an array of shape \(3, 4\)"):
        controller.step(np.concatenate([poses, poses[:, :1]], axis=1))
    theta = controller.step(poses)
    assert theta.shape == (3, 2)
    commands = controller.unicycle(poses)
    assert commands.shape == (3, 2) and np.all(np.abs(commands[:, 1]) <= 4.0) and np.all(commands[:, 0] <= 1.0)
    single = DmpcController.from_scenario(load_scenario("scenarios/dmpc-distributed-small.toml",
                                                        ["robots.count=3", 'mpc.mode="none"']))
    with pytest.raises(ValueError, match=r"positions \(N, 2\) with N = 3 robots, got an array of shape \(2, 3\)"):
        single.step(poses[:, :2].T)
    with pytest.raises(ValueError, match=r"got an array of shape \(4, 2\)"):
        single.step(np.zeros((4, 2)))


def test_a_host_loop_at_30_hz_drives_the_controller_with_no_hand_chosen_cycle():
    """The Robotarium's rate: the host places 6 unicycles, steps at 1/30 s and integrates the
    (v, omega) it is given; the MPC's cycle is chosen as 3 host steps (0.1 s)."""
    from curvetrack.starts import sample_positions

    scenario = load_scenario(UNICYCLES)
    rng = np.random.default_rng(0)
    poses = np.column_stack([sample_positions(rng, 6, (-3, 3, -3, 3), 0.8), rng.uniform(-3, 3, 6)])
    controller = DmpcController.for_host(scenario, 1 / 30, poses)
    assert controller.chosen == {"mpc.dt": pytest.approx(0.1), "mpc.horizon": pytest.approx(1.0),
                                 "host steps per cycle": 3}
    h = 1 / 30
    for _ in range(900):  # 30 s
        v, omega = controller.host_step(poses).T
        assert np.all((v >= 0) & (v <= 1.0)) and np.all(np.abs(omega) <= 4.0)
        mid = poses[:, 2] + omega * h / 2
        poses = np.column_stack([poses[:, 0] + h * v * np.cos(mid), poses[:, 1] + h * v * np.sin(mid),
                                 poses[:, 2] + omega * h])
    diagnostics = controller.diagnostics
    assert diagnostics.cycles == 300 and diagnostics.filter_steps == 900 * 6
    assert diagnostics.solver_failures <= 0.01 * diagnostics.solves
    assert np.abs(controller.plant.law.curve.alpha(poses[:, :2])).max() < 0.05


def test_a_host_step_must_divide_a_given_cycle():
    scenario = load_scenario("scenarios/dmpc-distributed-small.toml")
    positions = np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0]])
    chosen = DmpcController.for_host(scenario, 0.033, positions)
    assert chosen.chosen["mpc.dt"] == pytest.approx(0.099) and chosen.chosen["mpc.horizon"] == pytest.approx(0.99)
    with pytest.raises(ValueError, match=r"host_dt: 0.033 s does not divide the MPC cycle 0.1 s"):
        DmpcController.for_host(scenario, 0.033, positions, cycle=0.1)
    with pytest.raises(ValueError, match="host_dt: must be a positive"):
        DmpcController.for_host(scenario, 0.0, positions)
    with pytest.raises(ValueError, match="robots"):
        DmpcController.for_host(scenario, 0.05, np.array([[0.0, 0.0], [0.0, 0.1], [2.0, 2.0]]))  # in contact


def test_mode_none_applies_its_baseline_theta_from_the_start():
    scenario = load_scenario("scenarios/dmpc-distributed-small.toml", ['mpc.mode="none"', "baseline.theta=[0.2, 0.3]"])
    controller = DmpcController.from_scenario(scenario)
    assert np.allclose(controller.theta, [0.2, 0.3])


def test_scale_rescales_the_filter_and_the_unicycles_limits():
    from curvetrack.scenario.settings import DmpcScenario

    base = {"kind": "dmpc", "curve": {"name": "circle"}, "robots": {"dynamics": "unicycle"}, "safety": {"filter": "cbf"}}
    plain = DmpcScenario.model_validate(base)
    scaled = DmpcScenario.model_validate({**base, "scale": {"length": 0.5, "speed": 0.25}})  # T = 2
    assert scaled.safety.margin == pytest.approx(plain.safety.margin * 0.5)
    assert scaled.safety.gamma == pytest.approx(plain.safety.gamma / 2)
    assert scaled.safety.time_horizon == pytest.approx(plain.safety.time_horizon * 2)
    assert scaled.robots.max_speed == pytest.approx(plain.robots.max_speed * 0.25)
    assert scaled.robots.max_turn_rate == pytest.approx(plain.robots.max_turn_rate / 2)
    assert scaled.robots.look_ahead == pytest.approx(plain.robots.look_ahead * 0.5)
    explicit = DmpcScenario.model_validate({**base, "safety": {"filter": "cbf", "margin": 0.07}, "scale": {"length": 0.5}})
    assert explicit.safety.margin == 0.07  # a key the file gives keeps its value
