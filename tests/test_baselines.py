"""The baselines a user would pick instead of the MPC (issue 16): the law alone at a fixed theta
(``mpc.mode = "none"``), made safe by a reactive layer or not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from curvetrack.experiments.dmpc import build_config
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

    config = build_config(scenario)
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
