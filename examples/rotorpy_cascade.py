"""curvetrack's robust integral backstepping controller (Sec. 3.3) flying rotorpy's multirotor
on the figure-eight reference of Sec. 5.1.1 (docs/explanation/unicycles.md, "Other simulators").

rotorpy (the ``rotorpy`` package) integrates its own rigid body, motors and rotor limits; it is
given curvetrack's vehicle (mass, inertia, the "+" rotor layout, thrust and drag coefficients,
the rotor force limit as a speed limit) with its aerodynamics off and a motor lag of 1 ms (``--lag``),
commanded by collective thrust and body moments. The cascade's own loop flies it
(``simulate_cascade(config, engine=HostPlantEngine(...))``: the controller's period function, then
rotorpy's steps). The same controller on curvetrack's plant, with the same reference and no
disturbances, is the comparison.

    .venv/bin/python examples/rotorpy_cascade.py [--seconds 30]
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MPLBACKEND", "Agg")

import numpy as np  # noqa: E402

import curvetrack as ct  # noqa: E402

MOTOR_LAG = 0.001  # s, rotorpy's tau_m: near-instant, as curvetrack's rotors (rotorpy's own vehicles: 5 ms)


def rotorpy_params(params, lag: float = MOTOR_LAG) -> dict:
    """curvetrack's :class:`~curvetrack.dynamics.quadrotor.QuadrotorParams` as rotorpy's quad_params."""
    l = params.arm  # noqa: E741
    return {
        "mass": params.mass, "Ixx": params.inertia[0], "Iyy": params.inertia[1], "Izz": params.inertia[2],
        "Ixy": 0.0, "Iyz": 0.0, "Ixz": 0.0, "num_rotors": 4, "rotor_radius": 0.1,
        # the "+" layout of curvetrack's mixer: rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y; 1 and 3 one way
        "rotor_pos": {"r1": np.array([l, 0.0, 0.0]), "r2": np.array([0.0, l, 0.0]), "r3": np.array([-l, 0.0, 0.0]),
                      "r4": np.array([0.0, -l, 0.0])},
        "rotor_directions": np.array([1, -1, 1, -1]), "rI": np.zeros(3),
        "c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0, "k_eta": params.thrust_coefficient, "k_m": params.drag_coefficient,
        "k_d": 0.0, "k_z": 0.0, "k_h": 0.0, "k_flap": 0.0, "tau_m": lag, "rotor_speed_min": 0.0,
        "rotor_speed_max": float(np.sqrt(params.max_rotor_force / params.thrust_coefficient)), "motor_noise_std": 0.0,
        "k_w": 1, "k_v": 10, "kp_att": 544, "kd_att": 46.64,
    }


def _state(rotorpy_state: dict) -> np.ndarray:
    """rotorpy's state as curvetrack's (18,): position, velocity, R row-major, body rates."""
    from scipy.spatial.transform import Rotation

    rotation = Rotation.from_quat(rotorpy_state["q"]).as_matrix()  # scalar last, body to world
    return np.concatenate([rotorpy_state["x"], rotorpy_state["v"], rotation.ravel(), rotorpy_state["w"]])


class RotorpyPlant:
    """rotorpy's multirotors behind curvetrack's :class:`~curvetrack.sim.engines.HostPlant`
    interface: each keeps its own rotorpy state (rotor speeds included) between calls; ``step``
    applies the collective thrust and the body moments for ``dt`` and returns the states (N, 18)
    in curvetrack's layout."""

    def __init__(self, params, starts, lag: float = MOTOR_LAG):
        from rotorpy.vehicles.multirotor import Multirotor
        from scipy.spatial.transform import Rotation

        hover = float(np.sqrt(params.mass * params.gravity / 4 / params.thrust_coefficient))
        self.states = [{"x": starts.position[i].copy(), "v": np.zeros(3),
                        "q": Rotation.from_matrix(starts.rotation[i]).as_quat(), "w": np.zeros(3),
                        "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)} for i in range(starts.count)]
        # scipy's default rtol (1e-3) alone leaves millimetres of error
        self.vehicles = [Multirotor(rotorpy_params(params, lag), initial_state=state, control_abstraction="cmd_ctbm",
                                    aero=False, integrator_kwargs={"method": "RK45", "rtol": 1e-8, "atol": 1e-10})
                         for state in self.states]

    def step(self, states, thrust, torque, dt):
        for i, vehicle in enumerate(self.vehicles):
            command = {"cmd_thrust": float(thrust[i]), "cmd_moment": np.asarray(torque[i], dtype=float)}
            self.states[i] = vehicle.step(self.states[i], command, dt)
        return np.array([_state(state) for state in self.states])


def run(seconds: float = 30.0, lag: float = MOTOR_LAG) -> dict:
    """Fly the figure-eight on rotorpy and on curvetrack's plant; their RMS position errors after
    the transient (the tracking metrics of each trace)."""
    from curvetrack.dynamics.quadrotor import hover_state
    from curvetrack.experiments.cascade import build_tracking_config
    from curvetrack.experiments.metrics import quad_metrics
    from curvetrack.sim.cascade import simulate_cascade
    from curvetrack.sim.engines import HostPlantEngine

    scenario = ct.load_scenario("quad-figure-eight", [f"duration={seconds}", "disturbance=[]"])
    ours = quad_metrics(simulate_cascade(build_tracking_config(scenario)), scenario)
    config = build_tracking_config(scenario)
    plant = RotorpyPlant(config.controller.params, hover_state(config.initial_positions, config.initial_yaw), lag)
    engine = HostPlantEngine(plant, config.controller, config.rates)
    theirs = quad_metrics(simulate_cascade(config, engine=engine), scenario)
    return {"seconds": seconds, "lag_s": lag, "transient_s": scenario.simulation.transient,
            "rms_steady_rotorpy_m": theirs.rms_position_error_steady_m,
            "rms_steady_curvetrack_m": ours.rms_position_error_steady_m, "fallbacks": theirs.controller_fallbacks,
            "lost": theirs.lost_vehicles}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--lag", type=float, default=MOTOR_LAG, help="rotorpy's motor time constant [s]")
    args = parser.parse_args()
    out = run(args.seconds, args.lag)
    ratio = out["rms_steady_rotorpy_m"] / out["rms_steady_curvetrack_m"]
    print(f"figure-eight, {out['seconds']:g} s, motors {1e3 * out['lag_s']:g} ms, RMS position error after {out['transient_s']:g} s: rotorpy "
          f"{out['rms_steady_rotorpy_m']:.4f} m, curvetrack's plant {out['rms_steady_curvetrack_m']:.4f} m "
          f"(ratio {ratio:.3f})")


if __name__ == "__main__":
    main()
