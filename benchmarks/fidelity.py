"""The experiments behind "Where we differ from the dissertation, and why" (docs/explanation/fidelity.md).

    .venv/bin/python benchmarks/fidelity.py                 # every experiment (about 1.5 h on two cores)
    .venv/bin/python benchmarks/fidelity.py --list          # their names
    .venv/bin/python benchmarks/fidelity.py --only reset    # those whose name contains "reset"
    .venv/bin/python benchmarks/fidelity.py --table         # only print the table of what is stored
    .venv/bin/python benchmarks/fidelity.py --studies       # the three studies alone, their tables beside the text

Each experiment is one of the three Monte Carlo studies (``sweeps/fig5-12.toml``,
``sweeps/fig5-14.toml``, ``sweeps/centralized.toml``), restricted to the configurations it is
about, at the study's own trial counts and seeds (trial k has seed 100 + k in every experiment, so
the starts are the same), with one reading of the text changed by ``--set``. All run the fast
backend (``mpc.solver = "fast"``; the results page's spot check has it identical to Ipopt on these
problems). The sweeps are resumable: a rerun only runs what is not stored under ``--out``
(default ``runs/fidelity``).

The table has, per experiment and configuration: the trials with a collision (checked at every
integration sub-step, as ``metrics.json``'s ``collisions``) and with a collision at the 0.1 s cycle
samples alone (``collisions_at_cycles``); the trials in which every robot ends on the curve
(W(t_f) < 0.01) and the median and largest number of robots off it at t_f (``robots_off_curve``:
alpha^2 >= 0.01); the median W(t_f); the closest any two robots came.
"""

from __future__ import annotations

import argparse
import shutil
import csv
import json
import math
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field

from pathlib import Path
from _pages import IMAGES, published  # noqa: E402 - benchmarks/ is on the path of its scripts

ROOT = Path(__file__).resolve().parents[1]
STUDIES = {name: ROOT / "sweeps" / f"{name}.toml" for name in ("fig5-12", "fig5-14", "centralized")}
FAST = 'mpc.solver="fast"'


@dataclass(frozen=True)
class Experiment:
    name: str
    study: str
    reading: str  # what is changed, for the table
    overrides: tuple[str, ...] = ()
    grid: dict = field(default_factory=dict)  # grid key -> the values kept (default: all)
    series: tuple[str, ...] = ()  # the series kept (default: all)


SI_EXP_SHORT = {"mpc.avoidance": ["exponential"], "mpc.horizon": [0.3, 0.5]}
DI_SET_SHORT = {"mpc.avoidance": ["set"], "mpc.horizon": [0.3, 0.5]}
EXPONENTIAL = {"mpc.avoidance": ["exponential"]}

WHOLE = (  # readings the project offers, each over both distributed studies (the form: where it acts)
    ("reset", 'admm_reset = "previous"', ('mpc.admm_reset="previous"',), {}),
    ("apply-z", 'apply = "z"', ('mpc.apply="z"',), {}),
    ("form59", 'exponential_form = "5.9"', ('mpc.exponential_form="5.9"',), EXPONENTIAL),
    ("right", 'quadrature = "right"', ('mpc.quadrature="right"',), {}),
    ("linear", 'convergence = "linear"', ('mpc.convergence="linear"',), {}),
)
STARTS = (  # the starts' spacing ("a small safe distance": 2r + 0.2 m here)
    ("sep0.6", "min_separation = 0.6 (2r)", ("robots.min_separation=0.6",)),
    ("sep1.5", "min_separation = 1.5 (R)", ("robots.min_separation=1.5",)),
)

SHOWN = ("box_W_final", "box_solve_time")  # the box plots the fidelity and results pages show

EXPERIMENTS = [
    # The three studies as shipped.
    *(Experiment(f"{study}-defaults", study, "defaults") for study in STUDIES),
    # Algorithm 4.1's and the OCP's readings, over whole distributed studies.
    *(Experiment(f"{study}-{tag}", study, reading, sets, grid) for tag, reading, sets, grid in WHOLE
      for study in ("fig5-12", "fig5-14")),
    # The centralized problem (the form and eps_e: exponential repulsion only, where they act).
    *(Experiment(f"centralized-{tag}", "centralized", reading, sets, grid) for tag, reading, sets, grid in WHOLE[2:]),
    Experiment("centralized-eps0.2", "centralized", "eps_e = 0.2", ("mpc.eps_e=0.2",), EXPONENTIAL),
    Experiment("centralized-eps0.09", "centralized", "eps_e = 0.09 (r^2)", ("mpc.eps_e=0.09",), EXPONENTIAL),
    # Both schemes: the pairs the central cost sums, and the starts' spacing.
    Experiment("centralized-all-pairs", "centralized", 'central_repulsion = "all"', ('mpc.central_repulsion="all"',)),
    *(Experiment(f"centralized-{tag}", "centralized", reading, sets) for tag, reading, sets in STARTS),
    # The big curve's short horizons, single integrators, exponential repulsion.
    Experiment("fig5-14-si-eps0.09", "fig5-14", "eps_e = 0.09 (r^2)", ("mpc.eps_e=0.09",), SI_EXP_SHORT, ("single",)),
    *(Experiment(f"fig5-14-si-{tag}", "fig5-14", reading, sets, SI_EXP_SHORT, ("single",))
      for tag, reading, sets in STARTS),
    # Double integrators with set-based avoidance at the short horizons, on both curves.
    *(Experiment(f"{study}-di-{tag}", study, reading, sets, DI_SET_SHORT, ("double",))
      for study in ("fig5-12", "fig5-14") for tag, reading, sets in (
        ("euler", "plant: Euler at dt (the MPC's model)", ('simulation.integrator="euler"', "simulation.substeps=1")),
        *STARTS)),
]


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def sweep_file(experiment: Experiment, out: Path) -> Path:
    """The study's sweep file restricted to the experiment's configurations (base made absolute)."""
    import tomllib

    source = STUDIES[experiment.study]
    spec = tomllib.loads(source.read_text(encoding="utf-8"))
    grid = {key: experiment.grid.get(key, values) for key, values in spec.get("grid", {}).items()}
    series = [s for s in spec["series"] if not experiment.series or s["label"] in experiment.series]
    lines = [f"name = {_toml(experiment.name)}", f"base = {_toml(str((source.parent / spec['base']).resolve()))}",
             f"seed = {spec.get('seed', 0)}", "", "[grid]"]
    lines += [f"{_toml(key)} = {_toml(values)}" for key, values in grid.items()]
    for s in series:
        lines += ["", "[[series]]"] + [f"{key} = {_toml(value)}" for key, value in s.items()]
    path = out / "sweeps" / f"{experiment.name}.toml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def run(experiment: Experiment, out: Path, workers: int) -> float:
    command = [str(Path(sys.executable).parent / "curvetrack"), "sweep", str(sweep_file(experiment, out)),
               "--out", str(out / experiment.name), "--workers", str(workers), "--set", FAST]
    for override in experiment.overrides:
        command += ["--set", override]
    started = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{experiment.name}: curvetrack sweep exited {done.returncode}: {done.stderr.strip()[-400:]}")
    return time.perf_counter() - started


def _number(text: str) -> float:
    """A results.csv value; empty where metrics.json holds null (a W that is no longer finite: a
    run that diverged), read as inf."""
    return float(text) if text not in ("", None) else math.inf


def configuration_label(row: dict) -> str:
    parts = [row.get("series", ""), row.get("avoidance", "")]
    if row.get("horizon"):
        parts.append(f"Δ={row['horizon']}")
    return " ".join(p for p in parts if p)


def rows_of(experiment: Experiment, out: Path) -> list[dict]:
    path = out / experiment.name / "results.csv"
    if not path.exists():
        return []
    return list(csv.DictReader(path.open(encoding="utf-8")))


def table(experiments: list[Experiment], out: Path) -> str:
    lines = ["| experiment | setting | configuration | trials | with a collision (sub-steps) | (at the cycles) | "
             "all robots on the curve | robots off the curve: median (max) | W(t_f) median | closest [m] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for experiment in experiments:
        rows = rows_of(experiment, out)
        for label in dict.fromkeys(configuration_label(r) for r in rows):
            mine = [r for r in rows if configuration_label(r) == label]
            W = [_number(r["W_final"]) for r in mine]
            off = [int(r["robots_off_curve"]) for r in mine if r.get("robots_off_curve") not in (None, "")]
            at_cycles = [r for r in mine if r.get("collisions_at_cycles") not in (None, "")]
            lines.append(
                f"| {experiment.name} | {experiment.reading} | {label} | {len(mine)} | "
                f"{sum(int(r['collisions']) > 0 for r in mine)}/{len(mine)} "
                f"({sum(int(r['collisions']) for r in mine)} pairs) | "
                f"{sum(int(r['collisions_at_cycles']) > 0 for r in at_cycles)}/{len(at_cycles)} | "
                f"{sum(w < 0.01 for w in W)}/{len(mine)} | "
                + (f"{statistics.median(off):g} ({max(off)})" if off else "-")
                + f" | {statistics.median(W):.3g} | {min(float(r['min_pair_distance']) for r in mine):.3f} |")
    return "\n".join(lines)


# What the text says of each configuration of the three studies (Sec. 5.2), for the study tables.
TEXT = {
    "fig5-12": {"single": "no collision; set-based 'performs considerably better' in W(t_f)",
                "double set Δ=0.3": "collisions in 15/15", "double set Δ=0.5": "collisions in 5/15",
                "double exponential Δ=1.0": "W(t_f) 'the greatest among the presented groups'",
                "double": "no collision reported"},
    "fig5-14": {"single": "no collision; W(t_f) 'close to zero' in all", "double set Δ=0.3": "collisions in 14/15",
                "double": "no collision reported"},
    "centralized": {"single exponential": "one run (Fig. 5.8a)",
                    "single set": "one run (Fig. 5.8b): set-based 'slightly faster, since all robots end over the curve'",
                    "double": "one run each (Fig. 5.10): 'two robots are out of the curve in the end time'"},
}


def _text_for(study: str, label: str) -> str:
    parts, said = label.split(), TEXT[study]
    for key in (label, " ".join(parts[:2]), parts[0]):
        if key in said:
            return said[key]
    return ""


def study_table(experiment: Experiment, out: Path) -> str:
    """A study's table as on the fidelity page: ours per configuration beside what the text says."""
    path = out / experiment.name / "collisions.csv"
    if not path.exists():
        return f"({experiment.name}: not run)"
    summary = {r["configuration"]: r for r in csv.DictReader(path.open(encoding="utf-8"))}
    rows = rows_of(experiment, out)
    lines = ["| configuration | trials | trials with a collision | colliding pairs | closest [m] | W(t_f) median "
             "(quartiles) | all robots on the curve | robots off the curve, median (max) | median solve [ms] | "
             "the dissertation |", "|---|---|---|---|---|---|---|---|---|---|"]
    for configuration, s in summary.items():
        mine = [r for r in rows if r["configuration"] == configuration]
        if not mine:
            continue
        label = configuration_label(mine[0])
        W = sorted(_number(r["W_final"]) for r in mine)
        q = statistics.quantiles(W, n=4) if len(W) > 1 else [W[0]] * 3
        off = [int(r["robots_off_curve"]) for r in mine]
        lines.append(f"| {label} | {len(mine)} | {s['trials_with_collision']}/{len(mine)} | {s['colliding_pairs']} | "
                     f"{min(float(r['min_pair_distance']) for r in mine):.3f} | {statistics.median(W):.3g} "
                     f"({q[0]:.2g}–{q[2]:.2g}) | {sum(w < 0.01 for w in W)}/{len(mine)} | "
                     f"{statistics.median(off):g} ({max(off)}) | {float(s['solve_time_median_ms']):.3f} | "
                     f"{_text_for(experiment.study, label)} |")
    return "\n".join(lines)


def closest_table(experiments: list[Experiment], out: Path, thresholds=(0.6, 0.55, 0.5, 0.45)) -> str:
    """Trials whose closest pair came nearer than each threshold [m] (0.6 m = 2r is a contact):
    how the collision counts depend on what counts as one."""
    lines = ["| experiment | configuration | " + " | ".join(f"closer than {x:g} m" for x in thresholds) + " |",
             "|---|---|" + "---|" * len(thresholds)]
    for experiment in experiments:
        rows = rows_of(experiment, out)
        for label in dict.fromkeys(configuration_label(r) for r in rows):
            closest = [float(r["min_pair_distance"]) for r in rows if configuration_label(r) == label]
            if not any(c < thresholds[0] for c in closest):
                continue  # no contact at all: nothing depends on the definition
            lines.append(f"| {experiment.name} | {label} | "
                         + " | ".join(f"{sum(c < x for c in closest)}/{len(closest)}" for x in thresholds) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "fidelity")
    parser.add_argument("--only", default="", help="run the experiments whose name contains this")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--list", action="store_true", help="list the experiments and exit")
    parser.add_argument("--table", action="store_true", help="print the table of what is stored, run nothing")
    parser.add_argument("--studies", action="store_true",
                        help="run the three studies alone (defaults) and print their tables beside the text "
                             "(with --table: print only)")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("fidelity-studies" if args.studies else "fidelity-experiments", args.docs):
        chosen = [e for e in EXPERIMENTS if args.only in e.name]
        if args.studies:
            studies = [e for e in EXPERIMENTS if e.name.endswith("-defaults")]
            for e in studies if not args.table else ():
                print(f"{e.name:<28} {run(e, args.out, args.workers):7.1f} s", file=sys.stderr, flush=True)
            for e in studies:
                print(f"{e.study}:\n\n{study_table(e, args.out)}\n")
                if args.docs:  # the study's box plots beside its table
                    for figure in sorted((args.out / e.name).glob("box_*.png")):
                        if not figure.name.startswith(SHOWN):
                            continue
                        shutil.copy(figure, IMAGES / f"{e.study}-{figure.name}")
            print(closest_table([e for e in studies if e.study != "centralized"], args.out))
            return
        if args.list:
            for e in chosen:
                print(f"{e.name:<28} {e.study:<12} {e.reading}")
            return
        if not args.table:
            for e in chosen:
                seconds = run(e, args.out, args.workers)
                print(f"{e.name:<28} {seconds:7.1f} s", file=sys.stderr, flush=True)
        print(table(chosen, args.out))


if __name__ == "__main__":
    main()
