"""How reproducible the robust quad-8 run is (docs/explanation/results-5-1.md), ~20 s.

    .venv/bin/python benchmarks/quad8_sensitivity.py

The same run on the compiled engine (the default), on the mapped engine (CasADi's virtual
machine, evaluating the same expressions), and on the compiled engine with every start moved by
1e-12 m (round-off sized): W(t_f), collisions, the closest pair, and when the positions first
differ from the default run's by more than 1e-9, 1e-6, 1e-3 and 0.1 m.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from curvetrack.experiments.cascade import build_cascade_config
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.cascade import simulate_cascade

from curvetrack.sim.engines import CompiledEngine, MappedEngine
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def main() -> None:
    config = build_cascade_config(load_scenario("quad-8"))
    moved = dataclasses.replace(config, initial_positions=config.initial_positions + 1e-12)
    runs = {
        "compiled engine": simulate_cascade(config, CompiledEngine()),
        "mapped engine": simulate_cascade(dataclasses.replace(config), MappedEngine()),
        "compiled, starts + 1e-12 m": simulate_cascade(moved, CompiledEngine()),
    }
    for label, trace in runs.items():
        print(f"{label:<28} W(t_f) {trace.W[-1]:.4f}  collisions {len(trace.collision_pairs)}  "
              f"closest {trace.closest_pair_distance:.3f} m")
    reference = runs["compiled engine"]
    for label in ("mapped engine", "compiled, starts + 1e-12 m"):
        gap = np.abs(runs[label].position - reference.position).max(axis=(1, 2))
        firsts = [f"{threshold:g} m at {reference.t[np.argmax(gap > threshold)]:.2f} s" if (gap > threshold).any()
                  else f"{threshold:g} m never" for threshold in (1e-9, 1e-6, 1e-3, 0.1)]
        print(f"{label} vs the compiled engine: first difference above " + ", ".join(firsts))


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    with published("quad8-sensitivity", parser.parse_args().docs, text=True):
        main()
