"""Cost of the safety filter per robot and sub-step, for 12, 100 and 1000 robots (and more):
the compiled exact solver (the default) against ProxQP (proxsuite, the reference) on the same
QPs, and how far their answers are apart.

    python benchmarks/safety_filter.py [--counts 12 100 1000 10000] [--repeats 200]

Robots are spread at a density that gives each about 4-5 neighbours within range 1.5 m
(radius 0.3 m), with random velocities and commands, so that a third to two thirds of the
robots have an active constraint. One call filters every robot (neighbour search, constraints,
QPs); the time per robot is the call's wall time divided by N. Both are measured in the same
run, interleaved in blocks of 10 calls, on one thread. Double integrators with the paper's
"braking" barrier and with "stopping" (the default: its QPs and the sampled-data step that
scales each command towards braking), so that their costs compare within one run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from curvetrack.safety import SafetyFilter, SafetySettings, default_bounds
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts



def crowd(rng, n):
    side = 1.2 * np.sqrt(n)
    return rng.uniform(0, side, (n, 2)), rng.normal(0, 0.5, (n, 2)), rng.uniform(-1.0, 1.0, (n, 2))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[12, 100, 1000, 10000])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("safety-filter", args.docs):
        rng = np.random.default_rng(0)
        speed, acceleration = default_bounds(1.0, 2.0)
        print("| command | barrier | robots | exact: median / p95 [us per robot] | ProxQP: median / p95 [us per robot] | "
              "ratio | robots changed | max difference |")
        print("|---|---|---|---|---|---|---|---|")
        exact_median = {}
        for command, bound, barrier in (("velocity", speed, "-"), ("acceleration", acceleration, "braking"),
                                        ("acceleration", acceleration, "stopping")):
            settings = SafetySettings(filter="cbf", **({} if barrier == "-" else {"barrier": barrier}))
            exact = SafetyFilter(settings, 0.3, 1.5, bound, command=command, threads=1)
            reference = SafetyFilter(settings.model_copy(update={"solver": "proxsuite"}), 0.3, 1.5, bound, command=command,
                                     threads=1)
            for n in args.counts:
                p, v, u = crowd(rng, n)
                repeats = max(10, min(args.repeats, int(args.repeats * 100 / n)))
                fast, slow = [], []
                block = 10  # interleaved in blocks, so that neither solver runs on the other's cache
                for _ in range(max(1, repeats // block)):
                    for _ in range(block):
                        began = time.perf_counter()
                        a = exact(p, u, v, step=0.01)
                        fast.append(time.perf_counter() - began)
                    for _ in range(block):
                        began = time.perf_counter()
                        b = reference(p, u, v, step=0.01)
                        slow.append(time.perf_counter() - began)
                both = (a.status < 2) & (b.status < 2)
                difference = float(np.max(np.abs(a.command[both] - b.command[both]))) if both.any() else 0.0
                fast_us, slow_us = 1e6 * np.asarray(fast) / n, 1e6 * np.asarray(slow) / n
                exact_median[barrier, n] = float(np.median(fast_us))
                print(f"| {command} | {barrier} | {n} | {np.median(fast_us):.2f} / {np.percentile(fast_us, 95):.2f} | "
                      f"{np.median(slow_us):.1f} / {np.percentile(slow_us, 95):.1f} | "
                      f"{np.median(slow_us) / np.median(fast_us):.0f}x | {a.interventions} of {n} | {difference:.1e} |",
                      flush=True)
        print()
        print("Exact solver, stopping against braking in this run (median per robot): " + ", ".join(
            f"{n} robots {exact_median['stopping', n] / exact_median['braking', n]:.2f}x" for n in args.counts) + ".")


if __name__ == "__main__":
    main()
