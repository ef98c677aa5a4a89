"""The distributed MPC under lost messages and failing robots (docs/explanation/network.md): the 12-robot
small-curve scenario, 40 s, for each dynamics and avoidance scheme, with no loss, loss 0.2 and
0.5, and robot 0 crashing, going silent or getting stuck at t = 10 s, with neighbours' states
known from messages (Algorithm 4.1, line 8) and from the robots' own sensing, without and with
the safety filter (``safety.filter = "cbf"``: it sees what the robots' range sensors see, whatever
the MPC's states come from).

    python benchmarks/network_faults.py [--duration 40] [--workers 2] [--seed 1]

Prints one Markdown row per case: colliding pairs, the closest distance, W(t_f), the share of
messages lost and when robot 0 was first presumed dead.
"""

from __future__ import annotations

import argparse
import os

from concurrent.futures import ProcessPoolExecutor
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

CASES = {
    "no loss": [],
    "loss 0.2": ["network.loss=0.2"],
    "loss 0.5": ["network.loss=0.5"],
    "crash": ['fault=[{robot=0,at=10.0,kind="crash"}]'],
    "silent": ['fault=[{robot=0,at=10.0,kind="silent"}]'],
    "stuck": ['fault=[{robot=0,at=10.0,kind="stuck"}]'],
}
SYSTEMS = {
    "single, exponential": ['robots.dynamics="single"', 'mpc.avoidance="exponential"'],
    "single, set": ['robots.dynamics="single"', 'mpc.avoidance="set"'],
    "double, exponential": ['robots.dynamics="double"', 'mpc.avoidance="exponential"'],
}


def run(job: tuple[str, str, str, str, float, int]) -> tuple:
    os.environ.setdefault("CURVETRACK_THREADS", "1")  # the workers fill the cores
    from curvetrack.dmpc import compose
    from curvetrack.mpc.backends import backend_for
    from curvetrack.scenario.load import load_scenario
    from curvetrack.sim.dmpc import simulate_dmpc

    system, case, positions, filter_, duration, seed = job
    sets = [*SYSTEMS[system], *CASES[case], f'network.positions="{positions}"', f"duration={duration}", f"seed={seed}",
            'mpc.solver="auto"', f'safety.filter="{filter_}"']
    scenario = load_scenario("dmpc-distributed-small", sets)
    trace = simulate_dmpc(compose(scenario), backend_for(scenario.mpc))
    lost = trace.messages_lost.sum() / trace.messages_sent if trace.messages_sent else 0.0
    return (system, case, positions, filter_, len(trace.collision_pairs), float(trace.closest_pair_distance),
            float(trace.W[-1]), lost, trace.presumed_dead[0] if len(trace.presumed_dead) else float("nan"),
            trace.safety_infeasible, trace.safety_steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("network-faults", args.docs):
        jobs = [(system, case, positions, filter_, args.duration, args.seed) for system in SYSTEMS for case in CASES
                for positions in ("messages", "sensed") for filter_ in ("none", "cbf")
                if positions == "messages" or case in ("crash", "silent", "stuck")]
        print("| system | case | positions | filter | colliding pairs | closest [m] | W(t_f) | messages lost | "
              "robot 0 presumed dead [s] | filter infeasible |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        with ProcessPoolExecutor(args.workers) as pool:
            for system, case, positions, filter_, collisions, closest, W, lost, dead, infeasible, steps in pool.map(run, jobs):
                dead_text = "-" if dead != dead else f"{dead:.1f}"
                infeasible_text = f"{infeasible} of {steps}" if steps else "-"
                print(f"| {system} | {case} | {positions} | {filter_} | {collisions} | {closest:.3f} | {W:.3g} | {lost:.1%} | "
                      f"{dead_text} | {infeasible_text} |", flush=True)


if __name__ == "__main__":
    main()
