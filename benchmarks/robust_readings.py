"""The measurements behind README "Readings" for the cascade, rerun in one go (~20 s).

    .venv/bin/python benchmarks/robust_readings.py

1. Where the controller's xi'', xi''' come from: on the figure-eight with the rotor, thrust and
   torque limits removed (x100; rotors still cannot pull below 0 N;
   yaw matched at the start), does the robust controller stay
   bounded with ``acceleration = "model"`` and ``"measured"``, at 100 Hz and at 1 kHz?
2. The yaw anti-windup: the figure-eight as shipped (limits on, pi/2 initial yaw error) with
   ``controller.anti_windup = false``.

A vehicle counts as lost when its state became non-finite (``diverged_at_s``) or its position
error exceeded 10 m.
"""

from __future__ import annotations

import numpy as np

from curvetrack.experiments.runner import run_scenario
from curvetrack.scenario import load_scenario

FIGURE_EIGHT = "scenarios/quad-figure-eight.toml"
UNLIMITED = ["plant.max_rotor_force=1000.0", "plant.torque_limits=[400.0, 400.0, 42.5]",
             "plant.thrust_limits=[0.01, 4800.0]", "vehicle.yaw=1.5708"]


def report(label: str, overrides: list[str]) -> None:
    result = run_scenario(load_scenario(FIGURE_EIGHT, overrides))
    m = result.metrics
    error = np.linalg.norm(result.position - result.arrays["reference_position"], axis=-1)
    lost = m["diverged_at_s"] is not None or error.max() > 10.0
    # The first of: position error above 10 m, state no longer finite.
    times = [float(result.t[np.argmax(error > 10.0)])] if error.max() > 10.0 else []
    when = min(times + ([m["diverged_at_s"]] if m["diverged_at_s"] is not None else []), default=None)
    steady = m["rms_position_error_steady_m"]
    print(f"{label:<58} {'LOST at %5.1f s' % when if lost else 'bounded        '}  "
          f"RMS after 10 s {'-' if lost or steady is None else f'{steady:.4f} m'}  "
          f"rotor-saturated steps {sum(m['rotor_saturated_steps'])}", flush=True)


if __name__ == "__main__":
    print("1. limits removed (x100), yaw matched at the start, 60 s")
    for acceleration in ("model", "measured"):
        for rate in (100.0, 1000.0):
            for robust in ("true", "false"):
                report(f"acceleration {acceleration}, controller {rate:g} Hz, robust {robust}",
                       UNLIMITED + ["duration=60.0", f'controller.acceleration="{acceleration}"',
                                    f"controller.robust={robust}", f"simulation.controller_rate={rate}"])
    print("2. as shipped (limits on, pi/2 initial yaw error), 80 s, robust")
    for acceleration in ("model", "measured"):
        for windup in ("true", "false"):
            report(f"acceleration {acceleration}, anti_windup {windup}",
                   [f'controller.acceleration="{acceleration}"', f"controller.anti_windup={windup}"])
