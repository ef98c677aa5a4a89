"""DmpcController: the MPC cycle as a part any robot loop can call (one implementation, the one
simulate_dmpc uses), with every problem built up front, a neighbour limit and a time budget."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import curvetrack as ct
from curvetrack.admm.agent import neighbourhood
from curvetrack.admm.agent import limited_neighbourhood
from curvetrack.dmpc import DmpcController
from curvetrack.dmpc import compose
from curvetrack.mpc.backends import backend_for
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.dmpc import simulate_dmpc

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")


@pytest.mark.parametrize("mode, avoidance, dynamics", [
    ("distributed", "exponential", "single"), ("distributed", "set", "single"), ("distributed", "set", "double"),
    ("centralized", "exponential", "single"), ("centralized", "set", "single"),
])
def test_a_user_loop_calling_step_gives_the_simulators_theta(mode, avoidance, dynamics):
    """The same scenario, no noise: a loop of the user's own (the plant integrated exactly as the
    simulator does) calling step() applies the simulator's theta at every cycle, to round-off."""
    sets = [f'mpc.mode="{mode}"', f'mpc.avoidance="{avoidance}"', f'robots.dynamics="{dynamics}"', "duration=1.5",
            'mpc.solver="fast"', "robots.count=6"]
    scenario = load_scenario(SMALL, sets)
    config = compose(scenario)
    trace = simulate_dmpc(config, backend_for(scenario.mpc))

    controller = ct.DmpcController.from_scenario(scenario)
    controller_initial = config.initial_positions
    plant = controller.plant
    state = plant.initial_state(controller_initial)
    applied = []
    for _ in range(config.cycles):
        theta = controller.step(state[:, :2], state[:, 2:4] if state.shape[1] == 4 else None)
        applied.append(theta)
        state = plant.trajectory(state, theta, config.ocp.dt, config.integration.substeps, config.integration.integrator)[-1]
    np.testing.assert_allclose(np.array(applied), trace.theta, atol=1e-12, rtol=0)
    assert controller.cycle == config.cycles


def test_every_problem_is_built_when_the_controller_is_made(monkeypatch):
    from curvetrack.dmpc import distributed as module

    scenario = load_scenario(SMALL, ['mpc.solver="fast"', "duration=3.0", "mpc.max_neighbours=4"])
    made = DmpcController.from_scenario(scenario)
    assert sorted(made.strategy.local_problems) == [0, 1, 2, 3, 4]
    calls = []
    monkeypatch.setattr(module, "build_local_problem", lambda *a, **k: calls.append(a))
    config = compose(scenario)
    simulate_dmpc(config, controller=made)
    assert calls == [], "a cycle built a problem"


def test_a_robot_with_more_neighbours_than_the_limit_keeps_the_nearest():
    positions = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.7], [-0.9, 0.0], [0.0, -1.1], [5.0, 5.0]])
    nb, truncated = limited_neighbourhood(positions, 1.5, 2)
    assert set(nb.slots[0, 1:1 + nb.counts[0]]) == {1, 2}  # the two nearest of robot 0
    assert truncated[0] and not truncated[5]
    assert nb.counts.max() <= 2


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6), count=st.integers(1, 40), limit=st.integers(1, 6))
def test_limited_neighbourhoods_are_symmetric_bounded_and_whole_when_the_limit_allows(seed, count, limit):
    positions = np.random.default_rng(seed).uniform(-3, 3, size=(count, 2))
    nb, truncated = limited_neighbourhood(positions, 1.5, limit)
    assert nb.counts.max(initial=0) <= limit
    edges = {(i, int(j)) for i in range(count) for j in nb.slots[i, 1:1 + nb.counts[i]]}
    assert edges == {(j, i) for i, j in edges}  # symmetric, as ADMM needs
    for i in range(count):  # the reverse slots route a message back to its sender's slot
        for s in range(1, 1 + nb.counts[i]):
            j = nb.slots[i, s]
            assert nb.slots[j, nb.reverse[i, s]] == i
    full = neighbourhood(positions, 1.5)
    if full.counts.max(initial=0) <= limit:
        np.testing.assert_array_equal(nb.slots, full.slots)
        assert not truncated.any()
    else:
        assert truncated.any()


def test_a_time_budget_ends_admm_early_and_is_counted():
    scenario = load_scenario(SMALL, ['mpc.solver="fast"', "duration=1.0", "mpc.time_budget=1e-9"])
    controller = DmpcController.from_scenario(scenario)
    config = compose(scenario)
    trace = simulate_dmpc(config, controller=controller)
    assert trace.budget_stops == config.cycles
    assert set(trace.solve_iteration.tolist()) == {0}  # only the first iteration of every cycle ran
    from dataclasses import replace

    unlimited = simulate_dmpc(replace(config, time_budget=None), controller.strategy.backend)
    assert set(unlimited.solve_iteration.tolist()) == set(range(scenario.mpc.admm_iterations))


def test_command_is_the_double_integrators_acceleration_and_velocity_the_law():
    scenario = load_scenario(SMALL, ['robots.dynamics="double"', 'mpc.solver="fast"', "robots.count=4"])
    controller = DmpcController.from_scenario(scenario)
    rng = np.random.default_rng(3)
    positions, velocities = rng.uniform(-3, 3, (4, 2)), rng.normal(size=(4, 2))
    theta = rng.uniform(-1, 1, (4, 2))
    kappa = controller.law.velocity(positions, theta)
    jac = controller.law.jacobian(positions, theta)
    expected = np.einsum("nij,nj->ni", jac, velocities) - scenario.robots.kv * (velocities - kappa)
    np.testing.assert_allclose(controller.command(positions, velocities, theta), expected, atol=1e-12)
    np.testing.assert_allclose(controller.velocity(positions, theta), kappa)
    single = DmpcController.from_scenario(load_scenario(SMALL, ['mpc.solver="fast"']))
    with pytest.raises(ValueError, match="double"):
        single.command(positions, velocities)


@pytest.mark.parametrize("item, key", [("mpc.max_neighbours=0", "mpc.max_neighbours"),
                                       ("mpc.time_budget=0", "mpc.time_budget"),
                                       ("mpc.time_budget=-1.0", "mpc.time_budget"),
                                       ("scale.length=0", "scale.length"), ("scale.speed=-1.0", "scale.speed"),
                                       ("scale.bogus=1.0", "scale.bogus")])
def test_the_new_keys_are_validated(item, key, tmp_path):
    from typer.testing import CliRunner

    from curvetrack.cli import app

    result = CliRunner().invoke(app, ["run", SMALL, "--set", item, "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and key in result.output
    assert not (tmp_path / "o").exists()


def test_scaled_units_give_the_same_trajectories_in_scaled_units():
    """[scale] length 1/3, speed 0.14 (T = L / S): the small curve written in the new units
    (alpha(x / L, y / L)), every other default rescaled: positions / L and theta / S at the same
    cycles equal the unscaled run's to solver tolerance."""
    from curvetrack.curves.library import NAMED_CURVES
    from curvetrack.experiments.runner import run_scenario
    from curvetrack.scenario.settings import DmpcScenario

    length, speed = 1 / 3, 0.14
    time_unit = length / speed
    expr = NAMED_CURVES["quartic-small"]
    base = {"kind": "dmpc", "seed": 1, "curve": {"expr": expr}, "mpc": {"solver": "fast"}}
    plain = DmpcScenario.model_validate({**base, "duration": 8.0})
    scaled = DmpcScenario.model_validate({**base, "duration": 8.0 * time_unit,
                                          "curve": {"expr": expr.replace("x", "(3*x)").replace("y", "(3*y)")},
                                          "scale": {"length": length, "speed": speed}})
    assert scaled.mpc.dt == pytest.approx(0.1 * time_unit) and scaled.robots.radius == pytest.approx(0.1)
    a, b = run_scenario(plain), run_scenario(scaled)
    assert a.position.shape == b.position.shape
    np.testing.assert_allclose(b.position / length, a.position, atol=1e-5)
    np.testing.assert_allclose(b.arrays["theta"] / speed, a.arrays["theta"], atol=1e-5)
    assert a.metrics["collisions"] == b.metrics["collisions"]
    explicit = DmpcScenario.model_validate({**base, "robots": {"radius": 0.25}, "scale": {"length": 0.5}})
    assert explicit.robots.radius == 0.25 and explicit.robots.range == pytest.approx(0.75)  # explicit keys win


def test_the_centralized_problem_sums_the_repulsion_over_neighbours_or_over_all_pairs():
    """``mpc.central_repulsion``: (5.8) as written sums over j in Theta_i (within range R); "all"
    (a reading tried in docs/explanation/fidelity.md) over every pair. The mask the central NLP receives."""
    positions = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [5.0, 1.4], [-5.0, -5.0]])
    masks = {}
    for reading in ("neighbours", "all"):
        scenario = load_scenario(SMALL, ['mpc.mode="centralized"', 'mpc.solver="fast"', "robots.count=5",
                                         f'mpc.central_repulsion="{reading}"', "duration=0.1"])
        controller = DmpcController.from_scenario(scenario)
        sent, solve = [], controller.strategy.backend.solve
        controller.strategy.backend.solve = lambda problem, params, theta0: sent.append(np.array(params)) or solve(
            problem, params, theta0)
        theta = controller.step(positions)
        assert np.all(np.isfinite(theta))
        masks[reading] = sent[0][0, positions.size:]
    rows, cols = np.triu_indices(5, 1)
    within = {(0, 1), (2, 3)}
    np.testing.assert_array_equal(masks["neighbours"], [float((i, j) in within) for i, j in zip(rows, cols)])
    np.testing.assert_array_equal(masks["all"], np.ones(10))
