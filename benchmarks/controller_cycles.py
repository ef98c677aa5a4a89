"""Cycle times of the DMPC controller: problems built lazily (as before DmpcController) or up
front, and Ipopt with and without a time budget, on the 12-robot small-curve scenario.

    python benchmarks/controller_cycles.py [--duration 20]

Prints, per case: the median cycle time after the first cycle, the longest after the first and
its ratio to the median, the first cycle, and the cycles over 0.1 s (the cycle period). "lazy"
builds each local problem (and, for Ipopt, its solver) the first time a cycle meets its
neighbour count, as simulate_dmpc did before the controller; everything else is the same code.
"""

from __future__ import annotations

import argparse

import numpy as np

from curvetrack.dmpc import DistributedMpc, DmpcController, compose
from curvetrack.mpc.backends import backend_for
from curvetrack.mpc.problem import build_local_problem
from curvetrack.scenario.load import load_scenario

from curvetrack.sim.dmpc import simulate_dmpc
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


class _Lazy(dict):
    """The earlier behaviour: a local problem built when a cycle first needs it."""

    def __init__(self, plant, ocp):
        super().__init__()
        self.plant, self.ocp = plant, ocp

    def __missing__(self, count):
        self[count] = build_local_problem(self.plant, self.ocp, count)
        return self[count]


def case(solver: str, lazy: bool, budget: float | None, duration: float) -> dict:
    sets = [f'mpc.solver="{solver}"', f"duration={duration}"] + ([f"mpc.time_budget={budget}"] if budget else [])
    scenario = load_scenario("dmpc-distributed-small", sets)
    config = compose(scenario)
    backend = backend_for(scenario.mpc)
    if lazy:
        strategy = DistributedMpc(config.plant, config.count, config.ocp, config.admm, backend, config.comm_range,
                                  max_neighbours=1, time_budget=budget)
        strategy.local_problems = _Lazy(config.plant, config.ocp)
        strategy.max_neighbours = 10**6
        controller = DmpcController(strategy, config.plant)
        if solver == "ipopt":  # nor the Ipopt solver objects
            backend._solvers.clear()
    else:
        controller = None
    trace = simulate_dmpc(config, backend, controller=controller)
    times = trace.cycle_time_s * 1e3
    after = times[1:]
    return {"median_ms": float(np.median(after)), "max_ms": float(after.max()), "ratio": float(after.max() / np.median(after)),
            "first_ms": float(times[0]), "over_100ms": int((times > 100).sum()), "cycles": len(times),
            "budget_stops": trace.budget_stops, "W_final": float(trace.W[-1])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("controller-cycles", args.docs, text=True):
        print(f"12 robots, small curve, {args.duration:g} s; cycle times in ms")
        print(f"{'case':<34} {'median':>8} {'max':>8} {'max/med':>8} {'first':>8} {'>0.1 s':>8} {'stops':>6} {'W(t_f)':>8}")
        for solver, lazy, budget in (("fast", True, None), ("fast", False, None), ("ipopt", True, None),
                                     ("ipopt", False, None), ("ipopt", False, 0.08)):
            r = case(solver, lazy, budget, args.duration)
            name = f"{solver}, {'lazy' if lazy else 'built up front'}" + (f", budget {budget:g} s" if budget else "")
            print(f"{name:<34} {r['median_ms']:8.2f} {r['max_ms']:8.2f} {r['ratio']:8.2f} {r['first_ms']:8.2f} "
                  f"{r['over_100ms']:>4}/{r['cycles']:<3} {r['budget_stops']:>6} {r['W_final']:8.3g}")


if __name__ == "__main__":
    main()
