"""Six of IR-SIM's differential-drive robots on the small quartic, steered by curvetrack's
distributed MPC (docs/explanation/unicycles.md).

IR-SIM (the ``ir-sim`` package) integrates its own kinematics with its own velocity limits and
checks collisions itself; curvetrack only sees the poses it reports and returns (v, omega) for
each robot at every IR-SIM step (``DmpcController.for_host``: the MPC's cycle is chosen as a
whole number of IR-SIM steps). Prints IR-SIM's own collision count and the farthest robot from
the curve.

    .venv/bin/python examples/irsim_unicycles.py [--seconds 40] [--robots 6] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

import curvetrack as ct  # noqa: E402

STEP = 0.05  # s: IR-SIM's step (20 Hz)
WORLD = """world:
  height: 12
  width: 12
  offset: [-6, -6]
  step_time: {step}
  sample_time: {step}
  collision_mode: 'stop'
  control_mode: 'auto'
robot:
  - number: {count}
    distribution: {{name: 'manual'}}
    kinematics: {{name: 'diff'}}
    shape:
      - {{name: 'circle', radius: {radius}}}
    state: {states}
    vel_min: [{min_speed}, -{turn}]
    vel_max: [{max_speed}, {turn}]
    acce: [.inf, .inf]
"""


def run(seconds: float = 40.0, robots: int = 6, seed: int = 0) -> dict:
    """Drive IR-SIM's robots for ``seconds``; their collisions by IR-SIM's own check and how far
    each ends from the curve."""
    import irsim

    scenario = ct.load_scenario("dmpc-unicycles")
    limits = scenario.robots
    rng = np.random.default_rng(seed)
    starts = ct.sample_positions(rng, robots, (-3.0, 3.0, -3.0, 3.0), 2 * limits.radius + 0.2)
    poses = np.column_stack([starts, rng.uniform(-np.pi, np.pi, robots)])
    with tempfile.TemporaryDirectory() as folder:
        world = Path(folder) / "world.yaml"
        world.write_text(WORLD.format(step=STEP, count=robots, radius=limits.radius, min_speed=limits.min_speed,
                                      max_speed=limits.max_speed, turn=limits.max_turn_rate,
                                      states=[[float(x), float(y), float(p)] for x, y, p in poses]))
        env = irsim.make(str(world), display=False)
        controller = ct.DmpcController.for_host(scenario, STEP, poses)
        collided, steps = set(), int(round(seconds / STEP))
        for _ in range(steps):
            poses = np.array([robot.state[:3, 0] for robot in env.robot_list])
            commands = controller.host_step(poses)
            env.step([command.reshape(2, 1) for command in commands], action_id=0)
            collided |= {i for i, robot in enumerate(env.robot_list) if robot.collision_flag}
        poses = np.array([robot.state[:3, 0] for robot in env.robot_list])
        env.end()
    distance = controller.plant.law.curve.distance(poses[:, :2])
    return {"robots": robots, "seconds": seconds, "irsim_step_s": STEP, "chosen": controller.chosen,
            "robots_in_collision": sorted(collided), "max_distance_to_curve_m": float(distance.max()),
            "diagnostics": controller.diagnostics}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=40.0)
    parser.add_argument("--robots", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    out = run(args.seconds, args.robots, args.seed)
    print(f"IR-SIM, {out['robots']} diff-drive robots, {out['seconds']:g} s at {out['irsim_step_s']:g} s steps "
          f"(MPC cycle {out['chosen']['mpc.dt']:g} s): robots in collision by IR-SIM's check "
          f"{out['robots_in_collision'] or 'none'}, farthest from the curve {out['max_distance_to_curve_m']:.3f} m")


if __name__ == "__main__":
    main()
