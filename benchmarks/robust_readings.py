"""The measurements behind the cascade's readings (docs/explanation/readings.md), rerun in one go (~20 s).

    .venv/bin/python benchmarks/robust_readings.py

1. Where the controller's xi'', xi''' come from: on the figure-eight with the rotor, thrust and
   torque limits removed (x100; rotors still cannot pull below 0 N;
   yaw matched at the start), does the robust controller stay
   bounded with ``acceleration = "model"`` and ``"measured"``, at 100 Hz and at 1 kHz?
2. The yaw anti-windup: the figure-eight as shipped (limits on, pi/2 initial yaw error) with
   ``controller.anti_windup = false``.

A vehicle counts as lost as ``metrics.json`` says (``lost``): its position error exceeded
``simulation.lost_error`` (10 m), it tilted past 90 degrees, or its state became non-finite.
"""

from __future__ import annotations

from curvetrack.experiments.runner import run_scenario
from curvetrack.scenario import load_scenario
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

FIGURE_EIGHT = "quad-figure-eight"
UNLIMITED = ["plant.max_rotor_force=1000.0", "plant.torque_limits=[400.0, 400.0, 42.5]",
             "plant.thrust_limits=[0.01, 4800.0]", "vehicle.yaw=1.5708"]


def report(label: str, overrides: list[str]) -> None:
    result = run_scenario(load_scenario(FIGURE_EIGHT, overrides))
    m = result.metrics
    when = m["lost"][0]
    lost = when is not None
    steady = m["rms_position_error_steady_m"]
    print(f"{label:<58} {'LOST at %5.1f s' % when if lost else 'bounded        '}  "
          f"RMS after 10 s {'-' if lost or steady is None else f'{steady:.4f} m'}  "
          f"rotor-saturated steps {sum(m['rotor_saturated_steps'])}", flush=True)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    with published("robust-readings", parser.parse_args().docs, text=True):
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
