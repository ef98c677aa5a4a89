"""How the distributed MPC's time and memory grow with the number of robots (issue 29, "100,000 robots").

    python benchmarks/scale.py                          # 100 ... 100,000 robots (about 4 minutes)
    python benchmarks/scale.py --counts 100 1000 10000  # a quick look
    python benchmarks/scale.py --docs                   # also docs/_generated/scale.md and docs/img/scale.png

The bench's DMPC family (``curvetrack.studies.bench.bench_dmpc_scaling``): dmpc-distributed-small's
single integrators, distributed, the fast backend, at a fixed density (start box and curve both
scaled by sqrt(N / 12)). Each count runs in a fresh process: one cycle to build and warm up, then
``--cycles`` MPC cycles timed (all agents, all ADMM iterations, the plant and the collision
checks). Memory is the process's peak resident set (``ru_maxrss``), and the part of it above the
resident set just before the timed run's scenario was built (imports, compiled libraries).

The slopes are least-squares fits of log(time) and log(memory above the baseline) on log(N), over
the counts from 1000 up (below that the fixed Python costs of a cycle dominate).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import IMAGES, machine, published  # noqa: E402

COUNTS = (100, 300, 1000, 3000, 10_000, 30_000, 100_000)


def _resident_mb() -> float:
    with open("/proc/self/statm") as handle:
        pages = int(handle.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def one(count: int, cycles: int) -> dict:
    """Measure one count in this process (the child's side)."""
    import resource

    from curvetrack.dmpc import compose
    from curvetrack.mpc.fast import FastBackend
    from curvetrack.sim.dmpc import simulate_dmpc
    from curvetrack.studies.bench import _scaled_dmpc, _short

    backend = FastBackend()
    simulate_dmpc(_short(compose(_scaled_dmpc("dmpc-distributed-small", 12, 1)), 1), backend)  # compiled, loaded
    baseline = _resident_mb()
    config = compose(_scaled_dmpc("dmpc-distributed-small", count, cycles))
    simulate_dmpc(_short(config, 1), backend)  # warm-up: the local problems of every neighbour count built
    trace = simulate_dmpc(config, backend)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3  # kB on Linux
    return {"robots": count, "cycles": config.cycles, "s_per_cycle": trace.wall_time_s / config.cycles,
            "peak_mb": peak, "baseline_mb": baseline, "above_baseline_mb": peak - baseline,
            "mean_neighbours": float(trace.neighbour_counts.mean()), "threads": backend.threads,
            "colliding_pairs": len(trace.collision_pairs),
            "max_iter_share": trace.solve_status.count("max_iter") / max(len(trace.solve_status), 1)}


def slope(x, y) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.array([r["robots"] for r in rows], dtype=float)
    t = np.array([r["s_per_cycle"] for r in rows])
    m = np.array([r["above_baseline_mb"] for r in rows])
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, y, label, limit in ((axes[0], t, "s per MPC cycle", 10.0), (axes[1], m / 1e3, "GB above the baseline", 8.0)):
        ax.loglog(n, y, "o-", label="measured")
        ax.loglog(n, y[-1] * n / n[-1], "--", color="grey", label="slope 1")
        ax.axhline(limit, color="tab:red", lw=0.8, label=f"target {limit:g}")
        ax.set_xlabel("robots")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=list(COUNTS))
    parser.add_argument("--cycles", type=int, default=10)
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)  # the child: measure one count, print JSON
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/scale.md and the figure")
    args = parser.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.cycles)))
        return
    rows = []
    for count in args.counts:
        done = subprocess.run([sys.executable, __file__, "--one", str(count), "--cycles", str(args.cycles)],
                              check=True, capture_output=True, text=True)
        rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
        r = rows[-1]
        print(f"  {count} robots: {r['s_per_cycle']:.3f} s per cycle, peak {r['peak_mb']:.0f} MB", file=sys.stderr)
    with published("scale", args.docs):
        print(f"Distributed MPC at a fixed density (dmpc-distributed-small's single integrators, curve and start "
              f"box scaled by √(N/12)), fast backend, up to {rows[0]['threads']} threads; {args.cycles} cycles per "
              f"count after one warm-up cycle, each count in a fresh process; {machine()}.\n")
        print("| robots | s per MPC cycle | µs per robot and cycle | peak memory [MB] | above the baseline [MB] "
              "| mean neighbours | solves at max_iter |")
        print("|---|---|---|---|---|---|---|")
        for r in rows:
            print(f"| {r['robots']:,} | {r['s_per_cycle']:.4f} | {1e6 * r['s_per_cycle'] / r['robots']:.1f} | "
                  f"{r['peak_mb']:.0f} | {r['above_baseline_mb']:.0f} | {r['mean_neighbours']:.2f} | "
                  f"{100 * r.get('max_iter_share', 0.0):.2g} % |")
        big = [r for r in rows if r["robots"] >= 1000]
        if len(big) >= 2:
            n = [r["robots"] for r in big]
            print(f"\nLog-log slopes from {n[0]:,} to {n[-1]:,} robots: time {slope(n, [r['s_per_cycle'] for r in big]):.2f}, "
                  f"memory above the baseline {slope(n, [max(r['above_baseline_mb'], 1e-3) for r in big]):.2f}.")
        if args.docs:
            figure(rows, IMAGES / "scale.png")
            print("\n![time and memory per cycle against the robot count](../img/scale.png)")


if __name__ == "__main__":
    main()
