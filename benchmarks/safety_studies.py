"""The Monte Carlo studies with and without the safety filter, side by side (the safety page's tables).

    python benchmarks/safety_studies.py [--trials 10] [--docs]     # about 20 min on two cores

``fig5-12`` and ``fig5-14`` at ``--trials`` per configuration, with ``safety.filter = "none"`` and
``"cbf"``, the default solver and the same seeded starts; per configuration: the trials with a
collision, the colliding pairs, the closest distance and the median W(t_f) of each, the share of
commands the filter changed and found infeasible, and the median local solve time of each. Then
the other runs of the dissertation that collide, as the scenario files are (with Ipopt), without
and with the filter at several margins.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
from pathlib import Path

from curvetrack.experiments.kind import configuration_name
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

ROOT = Path(__file__).resolve().parents[1]


def _csv(path: Path) -> list[dict]:
    with open(path, encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _sweep(study: str, filter_: str, trials: int, out: Path) -> Path:
    directory = out / f"{study}-{filter_}"
    subprocess.run([sys.executable, "-m", "curvetrack.cli", "sweep", study, "--trials", str(trials), "--set",
                    f'safety.filter="{filter_}"', "--out", str(directory)], check=True, stdout=subprocess.DEVNULL,
                   cwd=ROOT)
    return directory


def table(none: Path, cbf: Path) -> str:
    closest = {}
    for tag, directory in (("none", none), ("cbf", cbf)):
        for row in _csv(directory / "results.csv"):
            key = (tag, row["configuration"])
            closest[key] = min(closest.get(key, float("inf")), float(row["min_pair_distance"]))
    lines = ["| configuration | none: trials with a collision | none: pairs | none: closest [m] | none: median W(t_f) | "
             "cbf: trials with a collision | cbf: pairs | cbf: closest [m] | cbf: median W(t_f) | commands changed | "
             "infeasible | median solve [ms] none / cbf |", "|" + "---|" * 12]
    for a, b in zip(_csv(none / "collisions.csv"), _csv(cbf / "collisions.csv")):
        c = a["configuration"]
        steps = int(b["safety_steps"]) or 1
        cells = [configuration_name(c)]
        for tag, row in (("none", a), ("cbf", b)):
            cells += [f"{row['trials_with_collision']}/{row['trials_done']}", row["colliding_pairs"],
                      f"{closest[tag, c]:.3f}", f"{float(row['W_final_median']):.3g}"]
        cells += [f"{int(b['safety_interventions']) / steps:.1%}", f"{int(b['safety_infeasible']) / steps:.2%}",
                  f"{float(a['solve_time_median_ms']):.3f} / {float(b['solve_time_median_ms']):.3f}"]
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    return "\n".join(lines)


def wall_times(none: Path, cbf: Path) -> str:
    """The median loop wall time of a trial without and with the filter (the trials' wall_time_s)."""
    none_s, cbf_s = (statistics.median(float(r["wall_time_s"]) for r in _csv(d / "results.csv")) for d in (none, cbf))
    return (f"Median loop wall time of a 40-s trial: {none_s:.2f} s without the filter, {cbf_s:.2f} s with it "
            "(the trials' `wall_time_s`, two sweep workers on a shared machine).")


NOISE = ["noise.power_db=-13"]
CASES = [  # (run, filter, scenario, overrides)
    ("dmpc-noise, −13 dB (σ = 0.22 m)", "none", "dmpc-noise", NOISE),
    ("dmpc-noise, −13 dB", "cbf, margin 0.05 m", "dmpc-noise", NOISE + ['safety.filter="cbf"']),
    ("dmpc-noise, −13 dB", "cbf, margin 0.2 m", "dmpc-noise", NOISE + ['safety.filter="cbf"', "safety.margin=0.2"]),
    ("dmpc-noise, −13 dB", "cbf, margin 0.35 m", "dmpc-noise", NOISE + ['safety.filter="cbf"', "safety.margin=0.35"]),
    ("dmpc-noise, −13 dB", "cbf, margin 0.5 m", "dmpc-noise", NOISE + ['safety.filter="cbf"', "safety.margin=0.5"]),
    ("dmpc-noise, −13 dB", 'cbf, margin 0.05 m, `measurement = "substep"`', "dmpc-noise",
     NOISE + ['safety.filter="cbf"', 'safety.measurement="substep"']),
    ("dmpc-distributed-20, double integrators", "none", "dmpc-distributed-20", ['robots.dynamics="double"']),
    ("dmpc-distributed-20, double integrators", "cbf", "dmpc-distributed-20",
     ['robots.dynamics="double"', 'safety.filter="cbf"']),
]


def cases(out: Path, reuse: bool = False) -> str:
    """The single runs (their directories under ``out``; ``reuse``: keep a run already there, which
    may come from older code: only to redo a table's layout)."""
    import shutil

    import curvetrack as ct

    lines = ["| run | filter | collisions | closest [m] | W(t_f) | commands changed | infeasible (braked) |",
             "|" + "---|" * 7]
    for k, (run, filter_, scenario, sets) in enumerate(CASES):
        directory = out / f"case-{k}"
        if directory.exists() and not reuse:
            shutil.rmtree(directory)
        if not (directory / "metrics.json").exists():
            argv = [sys.executable, "-m", "curvetrack.cli", "run", scenario, "--out", str(directory), "--no-report",
                    "--no-plots", "-q", *[a for x in [*sets, 'mpc.solver="ipopt"'] for a in ("--set", x)]]
            subprocess.run(argv, check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        m = ct.load(directory).metrics
        steps = m.safety_steps
        changed = f"{m.safety_interventions / steps:.1%}" if steps else "-"
        braked = f"{m.safety_infeasible / steps:.2%}" if steps else "-"
        lines.append(f"| {run} | {filter_} | {m.collisions} | {m.min_pair_distance:.3f} | {m.W_final:.3g} | {changed} | "
                     f"{braked} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=10)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "safety-studies")
    parser.add_argument("--docs", action="store_true", help="also write the tables to docs/_generated/")
    parser.add_argument("--reuse", action="store_true", help="keep the single runs already in --out (they may come from "
                        "older code; the sweeps resume from their store either way)")
    args = parser.parse_args()
    sweeps = {study: [_sweep(study, f, args.trials, args.out) for f in ("none", "cbf")] for study in ("fig5-12", "fig5-14")}
    with published("safety-studies", args.docs):
        for study, (none, cbf) in sweeps.items():
            print(f"{'Small' if study == 'fig5-12' else 'Big'} curve (`{study}`):\n\n{table(none, cbf)}\n\n"
                  f"{wall_times(none, cbf)}\n")
    with published("safety-cases", args.docs):
        print(cases(args.out, args.reuse))


if __name__ == "__main__":
    main()
