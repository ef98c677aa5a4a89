"""The table of "Unicycles and fixed-wing aircraft" (docs/explanation/unicycles.md), from a run of
the sweep unicycles.

    curvetrack sweep unicycles                        # 40 trials, into runs/unicycles
    .venv/bin/python benchmarks/unicycles.py runs/unicycles [--docs]

Per series: the trials with a collision (any sub-step), the closest pair, the commands' extremes
over every sub-step of every trial (speed, turn rate) against the limits, the trials in which
every robot ends within 5 cm of the curve (|alpha| / |grad alpha| at t_f), the farthest one,
and the local solves that failed (the robot keeps its last theta).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

SERIES = {
    "ground": "12 unicycles, small quartic, set-based + CBF (limits 0-1 m/s, 4 rad/s)",
    "fixed-wing-set": "6 fixed-wing, big quartic, set-based (0.5-1 m/s, 1 rad/s)",
    "fixed-wing-exponential": "6 fixed-wing, big quartic, exponential",
    "fixed-wing-set-cbf": "6 fixed-wing, big quartic, set-based + CBF",
}


def table(directory: Path) -> str:
    rows = list(csv.DictReader((directory / "results.csv").open(encoding="utf-8")))
    lines = ["| series | trials with a collision | closest pair [m] | speed over every sub-step [m/s] | largest turn rate "
             "[rad/s] | every robot within 5 cm at t_f | farthest at t_f [m] | solves failed |",
             "|---|---|---|---|---|---|---|---|"]
    for label, text in SERIES.items():
        mine = [r for r in rows if r["series"] == label]
        if not mine:
            continue
        number = lambda key: [float(r[key]) for r in mine]  # noqa: E731
        solves, failed = sum(int(r["solves"]) for r in mine), sum(int(r["solver_failures"]) for r in mine)
        lines.append(f"| {text} | {sum(int(r['collisions']) > 0 for r in mine)}/{len(mine)} | "
                     f"{min(number('min_pair_distance')):.3f} | {min(number('speed_min')):.3g} to "
                     f"{max(number('speed_max')):.3g} | {max(number('turn_rate_max')):.3g} | "
                     f"{sum(d <= 0.05 for d in number('max_curve_distance_final'))}/{len(mine)} | "
                     f"{max(number('max_curve_distance_final')):.3f} | {failed} of {solves} "
                     f"({100 * failed / solves:.2f} %) |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sweep", type=Path, help="the sweep's output directory (results.csv)")
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/unicycles.md")
    args = parser.parse_args()
    with published("unicycles", args.docs):
        print(table(args.sweep))


if __name__ == "__main__":
    main()
