"""The figures behind "Lost vehicles: the fragile figure-eight start" (docs/explanation/results-5-1.md), ~10 s.

    .venv/bin/python benchmarks/figure_eight_start.py [SWEEP_OUT_DIR]

1. From the shipped start, robust and nominal, with the dissertation's reference and with
   ``reference.ramp = 5``: the largest tilt, the rotor-saturated plant steps, the RMS error after
   10 s, and whether the vehicle was lost.
2. From a finished ``curvetrack sweep sweeps/quad-figure-eight-starts.toml`` (default
   runs/quad-figure-eight-starts): per configuration, the lost trials, when they were lost
   (min / median / max), and for them the median rotor-saturated steps and largest errors.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from curvetrack.experiments.runner import run_scenario
from curvetrack.scenario import load_scenario
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def shipped_start() -> None:
    for ramp in (0.0, 5.0):
        for robust in ("true", "false"):
            result = run_scenario(load_scenario("quad-figure-eight",
                                                [f"reference.ramp={ramp}", f"controller.robust={robust}"]))
            euler, m = result.arrays["euler"][:, 0], result.metrics
            tilt = np.degrees(np.arccos(np.clip(np.cos(euler[:, 0]) * np.cos(euler[:, 1]), -1.0, 1.0)))
            print(f"ramp {ramp:g} s, robust {robust:<5}: largest tilt {tilt.max():5.1f} deg, rotor-saturated steps "
                  f"{sum(m['rotor_saturated_steps']):5d}, RMS after 10 s {m['rms_position_error_steady_m'] * 1e3:.2f} mm, "
                  f"lost {m['lost'][0]}")


def sweep(directory: Path) -> None:
    with open(directory / "results.csv", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    for configuration in dict.fromkeys(r["configuration"] for r in rows):
        mine = [r for r in rows if r["configuration"] == configuration]
        lost = [r for r in mine if r["first_lost_s"]]
        line = f"{configuration:<28} lost {len(lost)}/{len(mine)}"
        if lost:
            times = np.array([float(r["first_lost_s"]) for r in lost])
            saturated = np.median([int(r["rotor_saturated_steps"]) for r in lost])
            errors = np.array([float(r["max_position_error_m"]) for r in lost])
            line += (f", at {times.min():.2f} / {np.median(times):.2f} / {times.max():.2f} s, median rotor-saturated "
                     f"steps {saturated:.0f}, largest error median {np.median(errors):.3g} m, max {errors.max():.3g} m")
        print(line)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", nargs="?", type=Path, default=Path("runs/quad-figure-eight-starts"))
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("figure-eight-start", args.docs, text=True):
        print("1. the shipped start")
        shipped_start()
        if (args.sweep / "results.csv").exists():
            print(f"2. the sweep in {args.sweep}")
            sweep(args.sweep)
        else:
            print(f"2. no sweep in {args.sweep}: run curvetrack sweep quad-figure-eight-starts first")
