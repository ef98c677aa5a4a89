"""The figures of "Obstacles" (docs/explanation/obstacles.md): the sweep's table, the solve time
with and without five obstacles, and the pillar of quad-obstacles against quad-4.

    curvetrack sweep obstacles                 # 160 trials, into runs/obstacles
    curvetrack sweep obstacles-reference       # the same without the obstacles (80 trials)
    .venv/bin/python benchmarks/obstacles.py runs/obstacles runs/obstacles-reference [--docs]
    .venv/bin/python benchmarks/obstacles.py --solve-time [--docs]
    .venv/bin/python benchmarks/obstacles.py --quad [--docs]

The table: per configuration, the trials in which a robot touched an obstacle (its centre closer
than its radius to the surface, at any integration sub-step), the contacts, the closest any robot's
centre came to a surface (contact below 0.3 m), the trials with a collision between robots, W(t_f)
and the robots off the curve at t_f, the share of the curve blocked, and the solver failures;
beside them the same seeds without the obstacles.

--solve-time: the fast backend's median local solve time, 12 robots of dmpc-obstacles, with the
five obstacles of ``FIVE`` and without any, both schemes, single and double integrators, cost and
constraint. First in closed loop (each run's own trajectory; runs alternated in one process:
ratios in one run, the machine is shared); then the same problems: the states of every cycle of
the run with the five obstacles handed to two distributed MPCs built from it, one with the
obstacles (every robot knowing all five) and one without, cycle by cycle in alternation, so that
both solve the same agents with the same neighbours.

--quad: quad-obstacles (a pillar through the curve) against quad-4, alone and with the barrier
filter, the pillar in the modulation (the default) or as the text's repulsion field: contacts,
the closest approach to the pillar, lost vehicles, W after the transient (median over
t >= 20 s, and W(t_f)).
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import sys
from pathlib import Path

import numpy as np
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

KEY = ("obstacles", "filter", "dynamics", "avoidance")
FIVE = ('obstacle=[{shape = "circle", center = [1.2, 0.0], radius = 0.4}, {shape = "circle", center = [-0.2, 0.3], '
        'radius = 0.3}, {shape = "circle", center = [2.6, -0.6], radius = 0.5}, {shape = "polygon", vertices = '
        '[[-2.6, -2.4], [-1.8, -2.4], [-2.2, -1.7]]}, {shape = "circle", radius = 0.3, path = '
        '["2.5 * cos(0.13 * t)", "-2.2 + 0.2 * sin(0.3 * t)"]}]')


def _rows(directory: Path) -> list[dict]:
    return list(csv.DictReader((directory / "results.csv").open(encoding="utf-8")))


def _median(values) -> float:
    values = [v for v in values if not math.isnan(v)]
    return statistics.median(values) if values else math.nan


def sweep_table(directory: Path, reference: Path | None) -> str:
    rows = _rows(directory)
    base: dict = {}
    if reference is not None and (reference / "results.csv").is_file():
        for row in _rows(reference):
            base.setdefault((row["filter"], row["dynamics"], row["avoidance"]), []).append(row)
    groups: dict = {}
    for row in rows:
        groups.setdefault(tuple(row[k] for k in KEY), []).append(row)
    lines = ["| obstacles | filter | dynamics | avoidance | trials touching an obstacle | contacts | closest to a surface [m] "
             "| trials with a robot collision | W(t_f) median | off the curve (median) | curve blocked | solver failures "
             "| without obstacles: robot collisions, W(t_f) median |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted(groups, key=lambda k: (k[0] != "cost", k[1] != "none", k[2] != "single", k[3])):
        mine = groups[key]
        contacts = [int(r["obstacle_collisions"]) for r in mine]
        other = base.get(key[1:], [])
        ref = (f"{sum(int(r['collisions']) > 0 for r in other)}/{len(other)}, "
               f"{_median([float(r['W_final']) for r in other]):.3g}") if other else "-"
        lines.append(
            f"| {key[0]} | {key[1]} | {key[2]} | {key[3]} | {sum(c > 0 for c in contacts)}/{len(mine)} | {sum(contacts)} | "
            f"{min(float(r['min_obstacle_distance']) for r in mine):.3f} | "
            f"{sum(int(r['collisions']) > 0 for r in mine)}/{len(mine)} | {_median([float(r['W_final']) for r in mine]):.3g} | "
            f"{_median([float(r['robots_off_curve']) for r in mine]):g} | "
            f"{100 * _median([float(r['curve_blocked']) for r in mine]):.0f} % | "
            f"{sum(int(r['solver_failures']) for r in mine)} of {sum(int(r['solves']) for r in mine)} | {ref} |")
    return "\n".join(lines)


def solve_times(repeats: int = 3, duration: float = 20.0) -> str:
    from curvetrack.experiments.runner import run_scenario
    from curvetrack.scenario.load import load_scenario

    cases = [(dynamics, scheme, mode) for dynamics in ("single", "double") for scheme in ("exponential", "set")
             for mode in ("cost", "constraint")]
    lines = ["| dynamics | avoidance | obstacles | closed loop: none [ms] | five [ms] | ratio | "
             "the same problems: none [ms] | five [ms] | ratio |",
             "|---|---|---|---|---|---|---|---|---|"]
    for dynamics, scheme, mode in cases:
        common = [f"robots.dynamics={dynamics}", f"mpc.avoidance={scheme}", f"mpc.obstacles={mode}",
                  f"duration={duration}", 'mpc.solver="fast"']
        times: dict = {"none": [], "five": []}
        for _ in range(repeats):  # alternated, so that both see the same load
            for label, extra in (("none", "obstacle=[]"), ("five", FIVE)):
                result = run_scenario(load_scenario(ROOT / "scenarios" / "dmpc-obstacles.toml", [*common, extra]))
                times[label].append(result.metrics.solve_time_ms.median)
        none, five = statistics.median(times["none"]), statistics.median(times["five"])
        same_none, same_five = same_problems(load_scenario(ROOT / "scenarios" / "dmpc-obstacles.toml", [*common, FIVE]))
        lines.append(f"| {dynamics} | {scheme} | {mode} | {none:.4f} | {five:.4f} | {five / none:.2f} | "
                     f"{same_none:.4f} | {same_five:.4f} | {same_five / same_none:.2f} |")
    return "\n".join(lines)


def same_problems(scenario) -> tuple[float, float]:
    """Median per-solve time [ms] of one distributed MPC without and one with the obstacles, on
    the states of every cycle of the run with them (the same agents, neighbours and warm starts)."""
    from dataclasses import replace

    from curvetrack.dmpc.blocks import compose
    from curvetrack.dmpc.distributed import DistributedMpc
    from curvetrack.experiments.runner import run_scenario
    from curvetrack.mpc.backends import backend_for
    from curvetrack.obstacles import Obstacles

    blocks = compose(scenario)
    run = run_scenario(scenario, config=blocks)
    bare = replace(blocks, obstacles=Obstacles(), ocp=blocks.ocp.replace(obstacle_terms=None))
    made = {label: DistributedMpc.from_blocks(b, backend_for(b.solver), None) for label, b in
            (("none", bare), ("five", blocks))}
    position, theta = np.asarray(run.arrays["position"]), np.asarray(run.arrays["theta"])
    velocity = np.asarray(run.arrays["velocity"])
    times: dict = {"none": [], "five": []}
    for cycle in range(len(theta)):
        measured = position[cycle] if blocks.plant.state_dim == 2 else np.concatenate([position[cycle],
                                                                                       velocity[cycle]], axis=1)
        last = theta[cycle - 1] if cycle else np.tile(blocks.ocp.theta_d, (len(measured), 1))
        for label in (("none", "five") if cycle % 2 else ("five", "none")):
            step = made[label].step(cycle, measured, last)
            times[label].extend(step.solves.times)
    return 1e3 * float(np.median(times["none"])), 1e3 * float(np.median(times["five"]))


def quad_table() -> str:
    from curvetrack.experiments.runner import run_scenario
    from curvetrack.scenario.load import load_scenario

    from curvetrack.views.plots import obstacles_of

    lines = ["| scenario | filter | vehicle contacts | pillar contacts | closest to the pillar [m] | lost | "
             "W median, t >= 20 s | the same, vehicles beyond R of the pillar | W(t_f) | W max |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    pillar = None
    cases = [("quad-obstacles", "none", ()), ("quad-obstacles", "cbf", ()),
             ("quad-obstacles", "none", ("obstacles.cascade=repulsion",)),
             ("quad-obstacles", "none", ("obstacles.cascade=repulsion", "obstacles.gain=2.0")),
             ("quad-obstacles", "cbf", ("obstacles.cascade=repulsion",)),
             ("quad-4", "none", ()), ("quad-4", "cbf", ())]
    for name, filter_, extra in cases:
        result = run_scenario(load_scenario(ROOT / "scenarios" / f"{name}.toml", [f'safety.filter="{filter_}"', *extra]))
        m, t, W = result.metrics, np.asarray(result.t), np.asarray(result.W)
        pillar = obstacles_of(result) or pillar
        squares = np.sum(np.asarray(result.arrays["alpha"]) ** 2, axis=2)  # (T, N)
        # the unblocked arcs: the vehicles farther than the range R from the pillar's surface at each sample
        away = np.stack([pillar.distances(p, 0.0)[0][:, 0] > result.scenario["robots"]["range"]
                         for p in result.position])
        late = t >= 20.0
        closest = "-" if m.min_obstacle_distance is None else f"{m.min_obstacle_distance:.3f}"
        label = name + "".join(f", {e.split('.', 1)[1]}" for e in extra)
        lines.append(f"| {label} | {filter_} | {m.collisions} | {m.obstacle_collisions} | {closest} | "
                     f"{m.lost_vehicles} | {float(np.median(W[late])):.3g} | "
                     f"{float(np.median(np.sum(squares * away, axis=1)[late])):.3g} | {m.W_final:.3g} | {m.W_max:.3g} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("sweep", nargs="?", type=Path, help="the sweep's output directory (results.csv)")
    parser.add_argument("reference", nargs="?", type=Path, help="the reference sweep's (no obstacles)")
    parser.add_argument("--solve-time", action="store_true", help="measure the solve time with and without obstacles")
    parser.add_argument("--quad", action="store_true", help="quad-obstacles against quad-4")
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/obstacles-*.md")
    args = parser.parse_args()
    if args.sweep is not None:
        with published("obstacles-sweep", args.docs):
            print(sweep_table(args.sweep, args.reference))
    if args.solve_time:
        with published("obstacles-solve-time", args.docs):
            print(solve_times())
    if args.quad:
        with published("obstacles-quad", args.docs):
            print(quad_table())
    if args.sweep is None and not args.solve_time and not args.quad:
        parser.error("give a sweep directory, --solve-time or --quad")


if __name__ == "__main__":
    main()
