"""Why dmpc-distributed-20 ends at W(t_f) 117.23 with Ipopt and 117.41 with fast (docs/explanation/speed.md), ~5 min.

    .venv/bin/python benchmarks/distributed20_sensitivity.py

1. The closed loop with the fast backend at its defaults, at a tighter tolerance without the
   step rule, and with one thread; with Ipopt at tol 1e-8 (the backend's default) and 1e-10.
2. Every 5th ADMM iteration of the fast run recorded and each local problem solved by Ipopt:
   the relative cost gap of the two optima (both costed by CasADi).
"""

from __future__ import annotations

import numpy as np

from curvetrack.admm.agent import local_groups
from curvetrack.studies.bench import RecordingBackend
from curvetrack.dmpc import compose
from curvetrack.mpc.backends import IpoptBackend
from curvetrack.mpc.fast import FastBackend
from curvetrack.scenario.load import load_scenario

from curvetrack.sim.dmpc import simulate_dmpc
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def main() -> None:
    config = compose(load_scenario("dmpc-distributed-20"))
    runs = [("fast", FastBackend()), ("fast, tol 1e-12, no step rule", FastBackend(tol=1e-12, step_tol=0.0)),
            ("fast, 1 thread", FastBackend(threads=1)), ("ipopt, tol 1e-8", IpoptBackend()),
            ("ipopt, tol 1e-10", IpoptBackend(tol=1e-10))]
    for label, backend in runs:
        trace = simulate_dmpc(config, backend)
        print(f"1. {label:<32} W(t_f) {trace.W[-1]:.4f}  collisions {len(trace.collision_pairs)}  "
              f"closest {trace.closest_pair_distance:.3f} m", flush=True)
    recorder = RecordingBackend(FastBackend())
    simulate_dmpc(config, recorder)
    ipopt, fast, gaps = IpoptBackend(), FastBackend(), []
    for call, (problem_for, arrays) in list(zip(recorder.calls, recorder.agent_calls))[::5]:
        whole = fast.solve_agents(problem_for, *arrays)
        _, members_of = local_groups(*arrays[:4], arrays[4], problem_for)
        for (problem, params, theta0), members in zip(call, members_of):
            reference = ipopt.solve(problem, params, theta0)
            cost = problem.cost_function().map(len(params))
            f_fast = np.asarray(cost(whole.theta[members, : problem.n_theta].T, params.T)).ravel()
            f_ipopt = np.asarray(cost(reference.theta.T, params.T)).ravel()
            gaps.extend(((f_fast - f_ipopt) / np.maximum(np.abs(f_ipopt), 1e-9))[reference.success].tolist())
    gaps = np.asarray(gaps)
    print(f"2. {len(gaps)} recorded problems: relative cost gap from {gaps.min():.1e} to {gaps.max():.1e}")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    with published("distributed20-sensitivity", parser.parse_args().docs, text=True):
        main()
