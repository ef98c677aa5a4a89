"""Quadrotor scenarios through the CLI: every file runs headless; bad input is refused in one line."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from curvetrack.cli import app
import curvetrack as ct
from curvetrack.experiments.result import RunResult
from curvetrack.scenario import load_scenario
from curvetrack.scenario.load import ScenarioError

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
QUAD = sorted((ROOT / "scenarios").glob("quad-*.toml"))
FIGURE_EIGHT = str(ROOT / "scenarios" / "quad-figure-eight.toml")
FOUR = str(ROOT / "scenarios" / "quad-4.toml")


def test_the_three_quadrotor_scenarios_are_there():
    assert {p.name for p in QUAD} >= {"quad-figure-eight.toml", "quad-4.toml", "quad-8.toml"}


@pytest.mark.parametrize("path", QUAD, ids=lambda p: p.stem)
def test_every_quadrotor_scenario_runs_headless(path, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), "--set", "duration=1.0"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert {"collisions", "min_pair_distance", "duration", "wall_time_s"} <= set(metrics)
    assert metrics["duration"] == pytest.approx(1.0)
    with np.load(out / "trajectory.npz") as data:
        n = data["position"].shape[1]
        assert data["position"].shape == (101, n, 3) and data["t"].shape == (101,)
        if "figure-eight" in path.stem:
            assert data["reference_position"].shape == (101, 1, 3)
            assert {"rms_position_error_m", "max_position_error_m"} <= set(metrics)
            figures = {"trajectories_3d.png", "states.png", "tracking_error.png", "inputs.png"}
        else:
            assert "W_final" in metrics and data["W"].shape == (101,)
            figures = {"trajectories_3d.png", "W.png", "inputs.png"}
    assert figures <= {p.name for p in out.iterdir()}
    loaded = RunResult.load(out)
    assert loaded.kind == metrics["kind"] and loaded.summary()
    redrawn = runner.invoke(app, ["plot", str(out)])
    assert redrawn.exit_code == 0 and "redrew" in redrawn.output, redrawn.output
    table = ct.markdown([(out, loaded)]).splitlines()
    assert len(table) == 3 and f"| {metrics['collisions']} |" in table[2]


def test_disturbance_can_be_replaced_from_the_command_line():
    scenario = load_scenario(FIGURE_EIGHT, [
        'disturbance=[{axis = "x", shape = "constant", amplitude = 2.0, frequency = 0.0, start = 10.0, end = 80.0}]'])
    assert len(scenario.disturbance) == 1 and scenario.disturbance[0].shape == "constant"
    assert load_scenario(FIGURE_EIGHT, ["controller.robust=false"]).controller.robust is False


def test_cascade_gains_default_to_5_4_even_when_one_is_overridden():
    scenario = load_scenario(FOUR, ["controller.robust=false"])
    assert scenario.controller.k4 == (35.0, 35.0, 35.0) and scenario.controller.k6 == 60.0


@pytest.mark.parametrize(
    "path, override, key",
    [
        (FIGURE_EIGHT, "controller.robust=1", "controller.robust"),
        (FIGURE_EIGHT, "controller.k1=[3.0, -1.0, 4.6]", "controller.k1"),
        (FIGURE_EIGHT, "controller.acceleration=\"oracle\"", "controller.acceleration"),
        (FIGURE_EIGHT, "controller.gain=3.0", "controller.gain"),
        (FIGURE_EIGHT, "reference.x=\"__import__('os').system('true')\"", "reference.x"),
        (FIGURE_EIGHT, "reference.z=\"1/(t - 5)\"", "reference"),
        (FIGURE_EIGHT, 'disturbance=[{axis = "w", shape = "sin", amplitude = 1.0, end = 2.0}]', "disturbance.axis"),
        (FIGURE_EIGHT, 'disturbance=[{axis = "x", shape = "sin", amplitude = 1.0, start = 5.0, end = 2.0}]', "disturbance.end"),
        (FIGURE_EIGHT, "simulation.controller_rate=300.0", "simulation.plant_rate"),
        (FIGURE_EIGHT, "duration=0.005", "duration"),
        (FIGURE_EIGHT, "plant.mass_scale=0.0", "plant.mass_scale"),
        (FOUR, "curve.alpha1=\"x**2 + z**2 - 1\"", "curve"),
        (FOUR, "robots.count=3", "robots.positions"),
        (FOUR, "robots.range=1.0", "robots.range"),
        (FOUR, "robots.augmented_radius=0.2", "robots"),
    ],
)
def test_bad_quadrotor_input_is_refused_in_one_line(path, override, key, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", path, "--out", str(out), "--set", override])
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("curvetrack: error: ") and key in lines[0], result.output
    assert not out.exists()


def test_scenario_errors_name_the_key_directly():
    with pytest.raises(ScenarioError, match=r"^robots: give exactly one of 'positions' or 'start_box'"):
        load_scenario(FOUR, ["robots.start_box=[-3.0, 3.0, -3.0, 3.0, 0.0, 1.0]"])


@pytest.mark.parametrize("engine", ["compiled", "mapped"])
def test_a_stopped_cascade_keeps_what_it_finished(tmp_path, engine):
    """Ctrl-C in the CLI sets the stop flag (see test_cli for the signal itself); the loop stops at
    the next field period (0.1 s: one engine call each) and the finished samples are saved."""
    from curvetrack.experiments.runner import run_scenario

    calls = {"n": 0}

    def stop_after_half_a_second():
        calls["n"] += 1
        return calls["n"] > 5

    settings = load_scenario(FOUR, ["duration=5.0", f'simulation.engine="{engine}"'])
    result = run_scenario(settings, should_stop=stop_after_half_a_second)
    assert result.metrics["interrupted"] is True and result.metrics["engine"] == engine
    assert result.metrics["duration"] == pytest.approx(0.49)
    result.save(tmp_path / "stopped", plots=False)
    assert RunResult.load(tmp_path / "stopped").position.shape == (50, 4, 3)


def test_ctrl_c_on_a_cascade_saves_the_finished_samples(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "curvetrack.cli", "run", FOUR, "--out", str(out), "--no-plots",
                             "--set", "duration=3600.0"],  # the compiled loop does 60 s in under a second
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    assert "curvetrack: running" in proc.stderr.readline()  # the loop runs, the handler is installed
    time.sleep(2)
    os.killpg(proc.pid, signal.SIGINT)
    time.sleep(0.4)  # a second Ctrl-C while the first stop is being saved costs nothing (it threw the run away)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and 0 < metrics["duration"] < 3600
    with np.load(out / "trajectory.npz") as data:
        assert data["position"].shape == (round(metrics["duration"] * 100) + 1, 4, 3)


def test_start_box_starts_are_seeded_and_separated():
    from curvetrack.experiments.cascade import build_cascade_config

    overrides = ["robots.positions=[]", "robots.start_box=[-3.0, 3.0, -3.0, 3.0, 0.0, 1.5]", "robots.count=10"]
    first = build_cascade_config(load_scenario(FOUR, overrides + ["seed=7"])).initial_positions
    again = build_cascade_config(load_scenario(FOUR, overrides + ["seed=7"])).initial_positions
    other = build_cascade_config(load_scenario(FOUR, overrides + ["seed=8"])).initial_positions
    np.testing.assert_array_equal(first, again)
    assert not np.allclose(first, other)
    assert first.shape == (10, 3) and first[:, 2].min() >= 0.0 and first[:, 2].max() <= 1.5
    gaps = np.linalg.norm(first[:, None] - first[None], axis=-1)[np.triu_indices(10, 1)]
    assert gaps.min() >= 0.8
