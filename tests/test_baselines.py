"""The baselines a user would pick instead of the MPC (issue 16): the law alone at a fixed theta
(``mpc.mode = "none"``), made safe by a reactive layer or not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from curvetrack.dmpc import compose
from curvetrack.experiments.runner import run_scenario
from curvetrack.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")


@pytest.mark.parametrize("dynamics, theta", [("single", None), ("double", None), ("single", (0.8, -0.3))])
def test_mode_none_applies_the_fixed_theta_exactly(dynamics, theta):
    """Every robot applies mpc.theta_d (or [baseline] theta) at every cycle, nothing is solved,
    and the trajectory is the plant integrated under that theta by the same integrator."""
    sets = ['mpc.mode="none"', f'robots.dynamics="{dynamics}"', "duration=3.0"]
    if theta is not None:
        sets.append(f"baseline.theta=[{theta[0]}, {theta[1]}]")
    scenario = load_scenario(SMALL, sets)
    result = run_scenario(scenario)
    expected = np.asarray(theta if theta is not None else scenario.mpc.theta_d)
    applied = result.arrays["theta"]
    assert applied.shape == (30, 12, 2)
    assert np.array_equal(applied, np.broadcast_to(expected, applied.shape))
    assert result.metrics["solves"] == 0 and result.metrics["mode"] == "none"

    config = compose(scenario)
    plant, state = config.plant, config.plant.initial_state(config.initial_positions)
    thetas = np.broadcast_to(expected, (12, 2))
    for cycle in range(config.cycles):
        state = plant.trajectory(state, thetas, config.ocp.dt, config.integration.substeps,
                                 config.integration.integrator)[-1]
    np.testing.assert_allclose(result.position[-1], state[:, :2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("args, key", [
    (['--set', 'mpc.mode="none"', '--set', 'baseline.theta=[1.5, 0.5]'], "baseline.theta"),
    (['--set', 'mpc.mode="none"', '--set', 'mpc.theta_d=[0.5, -1.2]'], "mpc.theta_d"),
    (['--set', 'baseline.theta=[0.5, 0.5]'], "baseline.theta"),
    (['--set', 'mpc.mode="none"', '--set', 'network.loss=0.1'], 'mode "none" sends no messages'),
])
def test_bad_baseline_keys_are_refused_in_one_line(args, key, tmp_path, refused_in_one_line):
    out = tmp_path / "out"
    refused_in_one_line(["run", SMALL, "--out", str(out), *args], key, out)


def _filter(kind: str, **settings):
    from curvetrack.safety import SafetyFilter, SafetySettings
    from curvetrack.safety.orca import OrcaFilter

    made = OrcaFilter if kind == "orca" else SafetyFilter
    return made(SafetySettings(filter=kind, **settings), radius=0.3, comm_range=1.5, bound=2 ** 0.5)


@pytest.mark.parametrize("kind", ["orca", "cbf"])
def test_two_robots_on_a_head_on_course_are_kept_apart(kind):
    """Two single integrators driven straight at each other at 1 m/s for 4 s (they would meet
    at 1 s): filtered at every 10 ms step, they never come closer than 2r = 0.6 m."""
    safety, h = _filter(kind), 0.01
    p = np.array([[-1.0, 0.0], [1.0, 0.02]])  # a hair off the axis, as measured positions are
    preferred = np.array([[1.0, 0.0], [-1.0, 0.0]])
    closest = np.inf
    for _ in range(400):
        v = safety(p, preferred, step=h).command
        p = p + h * v
        closest = min(closest, float(np.linalg.norm(p[0] - p[1])))
    assert closest > 0.6, closest
    unfiltered = np.array([[-1.0, 0.0], [1.0, 0.02]]) + 1.0 * preferred  # at 1 s, without a filter
    assert np.linalg.norm(unfiltered[0] - unfiltered[1]) < 0.6


@pytest.mark.parametrize("kind", ["orca", "cbf"])
def test_a_robot_with_no_neighbour_near_keeps_its_preferred_velocity(kind):
    """Robots farther apart than the range: every command comes out bit for bit, counted unchanged."""
    safety = _filter(kind)
    rng = np.random.default_rng(3)
    p = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0], [5.0, 5.0]])
    for _ in range(20):
        preferred = rng.uniform(-1.0, 1.0, size=(4, 2))
        result = safety(p, preferred, step=0.01)
        assert np.array_equal(result.command, preferred)
        assert result.interventions == 0
        p = p + 0.01 * result.command


def test_orca_in_a_run_keeps_the_law_alone_from_colliding():
    """The law alone at theta_d collides on the small curve (robots converge to the same points);
    with ORCA (or the barrier filter) the same starts do not."""
    runs = {f: run_scenario(load_scenario(SMALL, ['mpc.mode="none"', f'safety.filter="{f}"', "duration=20.0"])).metrics
            for f in ("none", "orca")}
    assert runs["none"]["collisions"] > 0
    assert runs["orca"]["collisions"] == 0 and runs["orca"]["min_pair_distance"] > 0.6
    assert runs["orca"]["safety_interventions"] > 0


@pytest.mark.parametrize("args, key", [
    (['--set', 'safety.filter="orca"', '--set', 'safety.time_horizon=0'], "safety.time_horizon"),
    (['--set', 'safety.filter="orca"', '--set', 'safety.time_horizon=-1.5'], "safety.time_horizon"),
    (['--set', 'safety.filter="orca"', '--set', 'robots.dynamics="double"'], "safety.filter"),
])
def test_bad_orca_keys_are_refused_in_one_line(args, key, tmp_path, refused_in_one_line):
    out = tmp_path / "out"
    refused_in_one_line(["run", SMALL, "--out", str(out), *args], key, out)


def test_orca_is_refused_for_the_cascade(tmp_path, refused_in_one_line):
    out = tmp_path / "out"
    refused_in_one_line(["run", str(ROOT / "scenarios" / "quad-4.toml"), "--out", str(out), "--set",
                         'safety.filter="orca"'], "safety.filter", out)


def test_time_to_w_below_one_and_the_compute_per_robot_and_cycle():
    """The two measures the baseline study adds: the first sample with W < 1 (against the saved
    W(t)), and the controller's and the filter's wall time per robot and cycle."""
    result = run_scenario(load_scenario(SMALL, ['mpc.mode="none"', 'safety.filter="cbf"', "duration=20.0",
                                                "curve.expr=\"0.125*x**4 - 0.15*x**2*y**2 + 0.075*y**4 - 1\""]))
    m, W, t = result.metrics, result.W, result.t
    first = int(np.argmax(W < 1.0))
    assert W[first] < 1.0 and np.all(W[:first] >= 1.0)
    assert m["time_to_W_below_1"] == pytest.approx(t[first])
    assert m["safety_time_s"] > 0 and m["compute_ms_per_robot_cycle"] > 0
    assert m["compute_ms_per_robot_cycle"] * 1e-3 * 12 * 200 >= m["safety_time_s"]
    never = run_scenario(load_scenario(SMALL, ['mpc.mode="none"', "duration=0.5"])).metrics
    assert never["time_to_W_below_1"] is None


def test_the_baseline_sweep_validates():
    """sweeps/baselines.toml: 3 curves x 2 counts x 18 methods (ORCA with single integrators
    only), 10 trials each, every trial's scenario valid."""
    from curvetrack.studies.sweep import load_sweep

    spec = load_sweep(ROOT / "sweeps" / "baselines.toml")
    configurations = {t.configuration for t in spec.trials}
    assert len(configurations) == 108 and len(spec.trials) == 1080
    assert {t.labels["curve.name"] for t in spec.trials} == {"quartic-small", "quartic-big", "star"}
    orca = [t for t in spec.trials if t.scenario.get("safety", {}).get("filter") == "orca"]
    assert orca and all(t.scenario["robots"]["dynamics"] == "single" for t in orca)
