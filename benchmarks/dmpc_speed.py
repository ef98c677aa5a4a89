"""Why the DMPC is slower to the curve than the law with a barrier filter (docs/explanation/dmpc-speed.md).

    .venv/bin/python benchmarks/dmpc_speed.py                 # 3 curves x 5 seeds per setting (about 6 min)
    .venv/bin/python benchmarks/dmpc_speed.py --seeds 2       # a quick look
    .venv/bin/python benchmarks/dmpc_speed.py --docs          # also docs/_generated/dmpc-speed.md and the figure

Three measurements on dmpc-baseline (12 single integrators, Sec. 5.2's weights, the fast backend):

1. **An isolated robot**: with ``admm_reset = "zero"`` (Algorithm 4.1, lines 6-7: y = z = 0 at
   every cycle) a robot with no neighbour runs n_max ADMM iterations of
   ``theta = (2 eta H theta_d + rho z) / (2 eta H + rho)``, ``z = theta``, from z = 0, so it applies
   ``theta_d (1 - r^n_max)`` with ``r = rho / (2 eta H + rho)``: (0.434, 0.484) for Sec. 5.2's
   weights, never theta_d. Printed against the robots with no neighbour in a seeded run.
2. **The applied theta against the distance to the nearest robot and the neighbour count**
   (binned medians over every robot and cycle): the figure.
3. **One change at a time** from the dissertation's settings: the median time to W < 1 over the
   seeds (a run that never gets there counts as never), the median W(t_f), the runs ending with
   every robot on the curve, and the runs with a collision, per curve; law + CBF beside them.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import IMAGES, machine, published  # noqa: E402

CURVES = ("quartic-small", "quartic-big", "star")
SET = ['mpc.avoidance="set"']
CASES = {  # label -> overrides of dmpc-baseline (single integrators)
    "law + CBF at θ_d": ['mpc.mode="none"', 'safety.filter="cbf"'],
    "DMPC set-based (Sec. 5.2)": SET,
    "+ admm_reset = previous": SET + ['mpc.admm_reset="previous"'],
    "+ previous, 20 iterations": SET + ['mpc.admm_reset="previous"', "mpc.admm_iterations=20"],
    "+ previous, horizon 2 s": SET + ['mpc.admm_reset="previous"', "mpc.horizon=2.0"],
    "+ previous, eps_s 0.1 m": SET + ['mpc.admm_reset="previous"', "mpc.eps_s=0.1"],
    "+ previous, eps_s 0.1 m, 10 iterations": SET + ['mpc.admm_reset="previous"', "mpc.eps_s=0.1",
                                                     "mpc.admm_iterations=10"],
    "DMPC tuned (mpc.tuning = tuned)": ['mpc.tuning="tuned"'],
    "DMPC exponential (Sec. 5.2)": ['mpc.avoidance="exponential"'],
    "+ admm_reset = previous ": ['mpc.avoidance="exponential"', 'mpc.admm_reset="previous"'],
    "+ previous, zeta 20": ['mpc.avoidance="exponential"', 'mpc.admm_reset="previous"', "mpc.zeta=20.0"],
}
BINS = (0.6, 0.7, 0.8, 0.9, 1.0, 1.25, 1.5, 2.0, 3.0, 5.0)


def _run(job):
    overrides, curve, seed = job
    from curvetrack.experiments.runner import run_scenario
    from curvetrack.scenario.load import load_scenario

    settings = load_scenario("dmpc-baseline", [f'curve.name="{curve}"', f"seed={seed}", *overrides])
    result = run_scenario(settings)
    m = result.metrics
    theta = result.arrays["theta"]
    position = result.position[:-1, :, :2]
    gap = np.linalg.norm(position[:, :, None] - position[:, None], axis=-1)
    gap[:, np.arange(gap.shape[1]), np.arange(gap.shape[1])] = np.inf
    nearest = gap.min(axis=2)
    neighbours = (gap <= settings.robots.range).sum(axis=2)
    return (m.time_to_W_below_1, m.W_final, m.robots_off_curve, m.collisions, theta.reshape(-1, 2),
            nearest.reshape(-1), neighbours.reshape(-1))


def _isolated(settings_overrides=SET):
    """Part 1: the predicted and the measured theta of robots with no neighbour."""
    from curvetrack.scenario.load import load_scenario

    s = load_scenario("dmpc-baseline", settings_overrides).mpc
    horizon = s.dt * round(s.horizon / s.dt)
    predicted = [td * (1 - (s.rho / (2 * eta * horizon + s.rho)) ** s.admm_iterations)
                 for td, eta in zip(s.theta_d, (s.eta1, s.eta2))]
    return predicted


def _binned(values: np.ndarray, key: np.ndarray, edges) -> list[tuple[float, float, float, float, int]]:
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        inside = (key >= lo) & (key < hi)
        if inside.sum() >= 20:
            q = np.percentile(values[inside], [25, 50, 75], axis=0)
            rows.append((lo, hi, q, int(inside.sum())))
    return rows


def _figure(samples: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for label, style in (("DMPC set-based (Sec. 5.2)", "tab:red"), ("+ admm_reset = previous", "tab:blue"),
                         ("DMPC tuned (mpc.tuning = tuned)", "tab:green")):
        if label not in samples:
            continue
        theta, nearest, count = samples[label]
        for ax, key, edges in ((axes[0], nearest, BINS), (axes[1], count, np.arange(-0.5, 12.5, 1.0))):
            rows = _binned(theta, key, edges)
            x = [(lo + hi) / 2 if ax is axes[1] else (lo + min(hi, 6)) / 2 for lo, hi, _, _ in rows]
            for k, dash in ((0, "-"), (1, "--")):
                mid = [q[1][k] for _, _, q, _ in rows]
                ax.plot(x, mid, dash, marker="o", color=style, label=f"{label}: θ_{k + 1}")
                ax.fill_between(x, [q[0][k] for _, _, q, _ in rows], [q[2][k] for _, _, q, _ in rows], color=style,
                                alpha=0.08)
    for ax in axes:
        ax.axhline(0.5, color="0.4", lw=0.8)
        ax.set_ylabel("applied θ (median, quartiles)")
        ax.grid(alpha=0.3)
    axes[0].axvline(0.8, color="0.6", ls=":", lw=1)
    axes[0].set_xlabel("distance to the nearest robot [m] (dotted: the set-based reach 2r + eps_s)")
    axes[1].set_xlabel("neighbours within the range R = 1.5 m")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="seeds per curve (100, 101, ...)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/dmpc-speed.md and the figure")
    args = parser.parse_args()
    seeds = range(100, 100 + args.seeds)
    jobs = [(overrides, curve, seed) for overrides in CASES.values() for curve in CURVES for seed in seeds]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_run, jobs, chunksize=1))
    per_case = len(CURVES) * len(seeds)
    samples, table = {}, []
    for c, label in enumerate(CASES):
        chunk = results[c * per_case:(c + 1) * per_case]
        samples[label] = tuple(np.concatenate([r[i] for r in chunk]) for i in (4, 5, 6))
        cells = [label]
        for k, curve in enumerate(CURVES):
            runs = chunk[k * len(seeds):(k + 1) * len(seeds)]
            times = [r[0] if r[0] is not None else float("inf") for r in runs]
            median = statistics.median(times)
            cells.append(f"{'never' if median == float('inf') else f'{median:.1f}'} / {statistics.median(r[1] for r in runs):.2g}"
                         f" / {sum(r[2] == 0 for r in runs)} / {sum(r[3] > 0 for r in runs)}")
        table.append(cells)
    with published("dmpc-speed", args.docs):
        predicted = _isolated()
        theta, nearest, count = samples["DMPC set-based (Sec. 5.2)"]
        alone = count == 0
        print(f"dmpc-baseline, 12 single integrators, fast backend, seeds {seeds.start}-{seeds.stop - 1} on "
              f"{', '.join(CURVES)}; {machine()}.\n")
        print(f"**An isolated robot** (no neighbour within R), Sec. 5.2's settings (`admm_reset = \"zero\"`, 5 "
              f"iterations): predicted θ = ({predicted[0]:.3f}, {predicted[1]:.3f}); applied, median over "
              f"{int(alone.sum())} robot-cycles: ({np.median(theta[alone, 0]):.3f}, {np.median(theta[alone, 1]):.3f}). "
              "With `admm_reset = \"previous\"`: "
              f"({np.median(samples['+ admm_reset = previous'][0][samples['+ admm_reset = previous'][2] == 0, 0]):.3f}, "
              f"{np.median(samples['+ admm_reset = previous'][0][samples['+ admm_reset = previous'][2] == 0, 1]):.3f}).\n")
        print("**Applied θ by neighbour count** (median θ_1 / θ_2 over every robot-cycle with that many neighbours "
              "within R):\n")
        headers = ["neighbours", *(label for label in ("DMPC set-based (Sec. 5.2)", "+ admm_reset = previous",
                                                        "DMPC tuned (mpc.tuning = tuned)"))]
        print("| " + " | ".join(headers) + " |\n|" + "---|" * len(headers))
        for n in range(0, 7):
            cells = [str(n)]
            for label in headers[1:]:
                th, _, cnt = samples[label]
                sel = cnt == n
                cells.append(f"{np.median(th[sel, 0]):.2f} / {np.median(th[sel, 1]):.2f} ({int(sel.sum())})"
                             if sel.sum() >= 20 else "-")
            print("| " + " | ".join(cells) + " |")
        print("\n**One change at a time** (per curve: median time to W < 1 [s] / median W(t_f) / runs with every "
              f"robot on the curve / runs with a collision, of {len(seeds)}):\n")
        print("| setting | " + " | ".join(CURVES) + " |\n|---|" + "---|" * len(CURVES))
        for cells in table:
            print("| " + " | ".join(cells) + " |")
        if args.docs:
            _figure(samples, IMAGES / "dmpc-theta-distance.png")
            print("\n![applied theta against the nearest distance](../img/dmpc-theta-distance.png)")


if __name__ == "__main__":
    main()
