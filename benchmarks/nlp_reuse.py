"""Why each NLP is built once and reused: the cost of building vs solving, measured in one run.

    .venv/bin/python benchmarks/nlp_reuse.py

Prints, for the centralized problem (12 robots) and a local problem (3 neighbours), the time
to build the CasADi expression graph plus the Ipopt solver object, and the median solve time.
"""

from __future__ import annotations

import time

import numpy as np

from curvetrack.curves import named_curve
from curvetrack.dynamics import make_dynamics
from curvetrack.starts import sample_positions
from curvetrack.fields import ParameterizedFieldLaw

from curvetrack.mpc import (
    IpoptBackend,
    OcpSettings,
    build_central_problem,
    build_local_problem,
)
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def measure(build, params, n_theta, repeats=20):
    start = time.perf_counter()
    problem = build()
    backend = IpoptBackend()
    backend._solver(problem)  # noqa: SLF001 - the solver object is what a rebuild would recreate
    build_s = time.perf_counter() - start
    times = backend.solve(problem, np.tile(params, (repeats, 1)), np.zeros((repeats, n_theta))).solve_time_s
    return build_s, float(np.median(times))


def main() -> None:
    rng = np.random.default_rng(0)
    for kind in ("single", "double"):
        dynamics = make_dynamics(kind, ParameterizedFieldLaw(named_curve("quartic-small")))
        settings = OcpSettings()
        d = dynamics.state_dim
        x0 = np.zeros((12, d))
        x0[:, :2] = sample_positions(rng, 12, (-2, 2, -2, 2), 0.8)
        n_pairs = 12 * 11 // 2
        central = measure(lambda: build_central_problem(dynamics, settings, 12),
                          np.concatenate([x0.ravel(), np.ones(n_pairs)]), 24)
        local = measure(lambda: build_local_problem(dynamics, settings, 3),
                        np.concatenate([x0[:4].ravel(), np.zeros(16)]), 8)
        for name, (build_s, solve_s) in (("central, 12 robots", central), ("local, 3 neighbours", local)):
            print(f"{kind:6s} {name:20s} build {build_s * 1e3:8.1f} ms   median solve {solve_s * 1e3:7.2f} ms"
                  f"   build/solve {build_s / solve_s:6.1f}x")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    with published("nlp-reuse", parser.parse_args().docs, text=True):
        main()
