"""The table and figures of "When the MPC pays off" (docs/explanation/baselines.md), from a run of the sweep baselines.

    curvetrack sweep sweeps/baselines.toml                       # 1080 trials, into runs/baselines
    .venv/bin/python benchmarks/baselines.py runs/baselines      # the table (markdown)
    .venv/bin/python benchmarks/baselines.py runs/baselines --figures docs

Per curve, robot count and dynamics, one row per method: trials with a collision (any sub-step),
the closest any pair came, the median W(t_f), the trials in which every robot ends on the curve
(W(t_f) < 0.01), the median time to W < 1 (over the trials that got there, and how many did),
and the median compute per robot per cycle (the controller's cycles and the safety filter:
``compute_ms_per_robot_cycle``). The figures are box plots of W(t_f), of the time to W < 1 and of
the compute, grouped by curve and count, coloured by method.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys

from pathlib import Path
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

METHODS = {  # series label after the dynamics -> what the table calls it
    "law": "law alone (θ_d)",
    "law-orca": "law + ORCA",
    "law-cbf": "law + CBF",
    "law-settled-orca": "law at the DMPC's θ + ORCA",
    "law-settled-cbf": "law at the DMPC's θ + CBF",
    "dmpc-exp": "DMPC, exponential",
    "dmpc-set": "DMPC, set-based",
    "dmpc-set-cbf": "DMPC, set-based + CBF",
    "dmpc-tuned": "DMPC, tuned",
    "dmpc-tuned-cbf": "DMPC, tuned + CBF",
}
CURVES = {"quartic-small": "small quartic", "quartic-big": "big quartic", "star": "star"}


def _number(text: str) -> float:
    return float(text) if text not in ("", None) else math.nan


def load(directory: Path) -> list[dict]:
    rows = list(csv.DictReader((directory / "results.csv").open(encoding="utf-8")))
    for row in rows:
        dynamics, method = row["series"].split("_", 1)
        row["dynamics"], row["method"] = dynamics, method
    return rows


def groups(rows: list[dict]):
    """(dynamics, curve, count) -> method -> its rows, in the table's order."""
    out: dict = {}
    for row in rows:
        out.setdefault((row["dynamics"], row["name"], int(row["count"])), {}).setdefault(row["method"], []).append(row)
    order = {name: k for k, name in enumerate(CURVES)}
    return dict(sorted(out.items(), key=lambda item: (item[0][0] != "single", order[item[0][1]], item[0][2])))


def _median(values: list[float]) -> float:
    values = [v for v in values if not math.isnan(v)]
    return statistics.median(values) if values else math.nan


def table(rows: list[dict]) -> str:
    lines = ["| dynamics | curve | N | method | trials with a collision | closest [m] | W(t_f) median | "
             "all on the curve | time to W < 1 [s], median (reached) | compute per robot per cycle [ms] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for (dynamics, curve, count), methods in groups(rows).items():
        for method in METHODS:
            mine = methods.get(method)
            if not mine:
                continue
            W = [_number(r["W_final"]) for r in mine]
            reached = [_number(r["time_to_W_below_1"]) for r in mine if r["time_to_W_below_1"] not in ("", None)]
            compute = _median([_number(r["compute_ms_per_robot_cycle"]) for r in mine])
            lines.append(
                f"| {dynamics} | {CURVES[curve]} | {count} | {METHODS[method]} | "
                f"{sum(int(r['collisions']) > 0 for r in mine)}/{len(mine)} | "
                f"{min(_number(r['min_pair_distance']) for r in mine):.3f} | {_median(W):.3g} | "
                f"{sum(w < 0.01 for w in W)}/{len(mine)} | "
                + (f"{statistics.median(reached):.1f} ({len(reached)}/{len(mine)})" if reached else f"- (0/{len(mine)})")
                + f" | {compute:.3f} |")
    return "\n".join(lines)


def filter_table(rows: list[dict]) -> str:
    """What the safety filter did, per dynamics and method that has one: the robot-sub-steps whose
    command it changed and those whose QP was infeasible (it brakes there), summed over the trials."""
    lines = ["| dynamics | method | robot-sub-steps | changed | infeasible | most changed in one trial |",
             "|---|---|---|---|---|---|"]
    for dynamics in ("single", "double"):
        for method in METHODS:
            mine = [r for r in rows if r["dynamics"] == dynamics and r["method"] == method]
            steps = sum(int(r["safety_steps"] or 0) for r in mine)
            if not steps:
                continue
            changed = sum(int(r["safety_interventions"] or 0) for r in mine)
            infeasible = sum(int(r["safety_infeasible"] or 0) for r in mine)
            worst = max((int(r["safety_interventions"] or 0), int(r["safety_steps"] or 0)) for r in mine)
            lines.append(f"| {dynamics} | {METHODS[method]} | {steps} | {changed} ({100 * changed / steps:.1f} %) | "
                         f"{infeasible} ({100 * infeasible / steps:.1f} %) | {worst[0]} of {worst[1]} |")
    return "\n".join(lines)


def figures(rows: list[dict], out: Path, prefix: str = "baselines") -> list[Path]:
    import numpy as np

    from curvetrack.views.plots import boxplot_grouped

    written = []
    measures = (("W_final", "W(t_f)", True), ("time_to_W_below_1", "time to W < 1 [s]", False),
                ("compute_ms_per_robot_cycle", "compute per robot per cycle [ms]", True))
    for dynamics in ("single", "double"):
        for key, label, log in measures:
            boxes = []
            for (dyn, curve, count), methods in groups(rows).items():
                if dyn != dynamics:
                    continue
                for method in METHODS:
                    mine = methods.get(method)
                    if not mine:
                        continue
                    values = np.array([_number(r[key]) for r in mine], dtype=float)
                    collided = sum(int(r["collisions"]) > 0 for r in mine)
                    boxes.append((f"{CURVES[curve]}, N = {count}", METHODS[method], values[np.isfinite(values)],
                                  f"{collided}/{len(mine)}" if key == "W_final" else ""))
            path = out / f"{prefix}-{key}-{dynamics}.png"
            boxplot_grouped(boxes, label, path, log=log, title=f"{prefix}, {dynamics} integrators"
                            + (" (under each box: trials with a collision)" if key == "W_final" else ""),
                            colour_title="method", palette_order=list(METHODS.values()))
            written.append(path)
    return written


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sweep", type=Path, help="the sweep's output directory (results.csv)")
    parser.add_argument("--figures", type=Path, default=None, help="write the box plots into this directory")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    parser.add_argument("--page", default="baselines", help="the generated page's name (docs/_generated/PAGE.md) and "
                        "the figures' prefix")
    args = parser.parse_args()
    with published(args.page, args.docs):
        rows = load(args.sweep)
        print(table(rows))
        print("\nThe safety filter's work (robots with ORCA or the barrier filter):\n")
        print(filter_table(rows))
        if args.figures is not None:
            for path in figures(rows, args.figures, args.page):
                print(f"wrote {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
