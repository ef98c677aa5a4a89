"""Outside worlds (examples/): curvetrack's controller driving another simulator's robots, judged
by that simulator's own checks."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_irsims_robots_follow_the_curve_and_irsim_sees_no_collision():
    pytest.importorskip("irsim")
    out = _example("irsim_unicycles").run(seconds=25.0, robots=6, seed=0)
    assert out["robots_in_collision"] == []
    assert out["max_distance_to_curve_m"] < 0.1
    assert out["chosen"]["host steps per cycle"] == 2  # 0.1 s of MPC cycle at IR-SIM's 0.05 s steps
    assert out["diagnostics"].solver_failures <= 0.01 * out["diagnostics"].solves


def test_irsims_collision_check_does_see_collisions():
    """The negative control: two of its robots driven head-on collide by its own check."""
    irsim = pytest.importorskip("irsim")
    example = _example("irsim_unicycles")
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        world = Path(folder) / "world.yaml"
        world.write_text(example.WORLD.format(step=0.05, count=2, radius=0.3, min_speed=0.0, max_speed=1.0, turn=4.0,
                                              states=[[-1.0, 0.0, 0.0], [1.0, 0.0, np.pi]]))
        env = irsim.make(str(world), display=False)
        seen = False
        for _ in range(60):
            env.step([np.array([[1.0], [0.0]]), np.array([[1.0], [0.0]])], action_id=0)
            seen |= any(robot.collision_flag for robot in env.robot_list)
        env.end()
    assert seen


def test_rotorpys_multirotor_flies_the_figure_eight_with_curvetracks_controller():
    pytest.importorskip("rotorpy")
    out = _example("rotorpy_cascade").run(seconds=12.0)
    assert out["fallbacks"] == 0 and out["lost"] == 0
    assert out["rms_steady_rotorpy_m"] < 0.01 and out["rms_steady_curvetrack_m"] < 0.01
    assert 0.5 < out["rms_steady_rotorpy_m"] / out["rms_steady_curvetrack_m"] < 2.0  # 40 s: 0.92 (the docs)


def test_the_stepper_on_curvetracks_plant_is_the_cascades_own_loop():
    """BacksteppingStepper advanced from NumPy, on curvetrack's plant period by period, gives the
    simulator's trajectory bit for bit (figure-eight with its disturbances, measured reading)."""
    from curvetrack.controllers.backstepping import BacksteppingStepper
    from curvetrack.dynamics.quadrotor import hover_state
    from curvetrack.experiments.cascade import build_tracking_config
    from curvetrack.scenario.load import load_scenario
    from curvetrack.sim.cascade import _reference_rows, simulate_cascade

    scenario = load_scenario(ROOT / "scenarios" / "quad-figure-eight.toml", ["duration=4.0"])
    config = build_tracking_config(scenario)
    trace = simulate_cascade(config)
    rates, mass = config.rates, config.controller.params.mass
    period = 1 / rates.controller_rate
    stepper = BacksteppingStepper(config.controller, period, 1)
    motion = config.plant.period_function(1 / rates.plant_rate, rates.plant_steps)
    x = hover_state(config.initial_positions, config.initial_yaw).pack()
    positions = [x[0, :3].copy()]
    for k in range(config.periods):
        t = k * period
        b = config.disturbance.at(t + np.arange(2 * rates.plant_steps + 1) / (2 * rates.plant_rate)).reshape(1, -1)
        est = np.column_stack([config.disturbance.at(np.array([t])), config.disturbance.rate_at(np.array([t]))]) / mass
        u = stepper.step(x, _reference_rows(config.guidance, np.array([t]))[0], est)
        x = np.asarray(motion(x.T, u.T, b.T)[0]).T
        positions.append(x[0, :3].copy())
    assert np.array_equal(np.array(positions), trace.position[:, 0])


def test_the_cascade_flies_a_host_plant_as_its_own():
    """HostPlantEngine with curvetrack's own plant behind the HostPlant interface (one plant step
    at a time from NumPy) flies quad-4 as the compiled engine does (no disturbances: a host's own)."""
    import casadi as ca

    from curvetrack.experiments.cascade import build_cascade_config
    from curvetrack.scenario.load import load_scenario
    from curvetrack.sim.cascade import simulate_cascade
    from curvetrack.sim.engines import HostPlantEngine

    scenario = load_scenario(ROOT / "scenarios" / "quad-4.toml", ["duration=3.0", "disturbance=[]"])
    config = build_cascade_config(scenario)
    dt = 1.0 / config.rates.plant_rate
    one_step = config.plant.period_function(dt, 1)

    class Ours:  # curvetrack's plant, as another simulator would offer it
        def step(self, states, thrust, torque, step):
            u = np.column_stack([thrust, np.zeros((len(thrust), 2)), torque])
            mapped = one_step.map(len(states))
            return np.asarray(mapped(states.T, u.T, np.zeros((9, len(states))))[0]).T

    reference = simulate_cascade(config)
    hosted = simulate_cascade(build_cascade_config(scenario), engine=HostPlantEngine(Ours(), config.controller,
                                                                                      config.rates))
    assert hosted.engine == "host"
    assert np.allclose(hosted.position, reference.position, atol=1e-9)
