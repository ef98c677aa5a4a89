"""The robust quad-8 run under three implementations that agree to round-off (README Sec. 5.1), ~20 s.

    .venv/bin/python benchmarks/quad8_sensitivity.py

The compiled loop (the default), the Python loop with the compiled plant, and the Python loop with
the NumPy plant: W(t_f), collisions, and when their positions first differ by more than 1e-9,
1e-6, 1e-3 and 0.1 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from curvetrack.experiments.cascade import build_cascade_config
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.cascade import simulate_cascade


def main() -> None:
    config = build_cascade_config(load_scenario("scenarios/quad-8.toml"))
    runs = {
        "compiled loop": simulate_cascade(config),
        "Python loop, compiled plant": simulate_cascade(dataclasses.replace(config, compiled_loop=False)),
        "Python loop, NumPy plant": simulate_cascade(dataclasses.replace(config, compiled_loop=False,
                                                                         compiled_plant=False)),
    }
    for label, trace in runs.items():
        print(f"{label:<30} W(t_f) {trace.W[-1]:.4f}  collisions {len(trace.colliding_pairs)}  "
              f"closest {trace.min_pair_distance.min():.3f} m")
    reference = runs["Python loop, NumPy plant"]
    for label in ("compiled loop", "Python loop, compiled plant"):
        gap = np.abs(runs[label].position - reference.position).max(axis=(1, 2))
        firsts = [f"{threshold:g} m at {reference.t[np.argmax(gap > threshold)]:.2f} s" if (gap > threshold).any()
                  else f"{threshold:g} m never" for threshold in (1e-9, 1e-6, 1e-3, 0.1)]
        print(f"{label} vs NumPy plant: first difference above " + ", ".join(firsts))


if __name__ == "__main__":
    main()
