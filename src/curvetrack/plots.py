"""Figures of a run (Figs. 5.8, 5.9, 5.16) and of a sweep (Figs. 5.12, 5.14).

Plotting lives here, apart from the numerics; everything uses matplotlib's Agg backend so
that it works headless.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from curvetrack.curves.planar import curve_from_expression  # noqa: E402

if TYPE_CHECKING:  # pragma: no cover
    from curvetrack.experiments.result import RunResult

__all__ = ["plot_run", "plot_trajectories", "plot_W", "plot_solve_times", "plot_theta", "boxplot_groups"]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _curve_contour(ax, expr: str, bounds: tuple[float, float, float, float]) -> None:
    curve = curve_from_expression(expr)
    xs = np.linspace(bounds[0], bounds[1], 300)
    ys = np.linspace(bounds[2], bounds[3], 300)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)
    alpha = curve.alpha(grid)
    ax.contour(xs, ys, alpha, levels=[0.0], colors="k", linewidths=1.5)


def plot_trajectories(result: "RunResult", path: Path) -> Path:
    """Trajectories with the curve, start (o) and end (disc of the robot's radius) markers."""
    position = result.position
    radius = result.scenario["robots"]["radius"]
    lo = position.reshape(-1, 2).min(axis=0) - 0.5
    hi = position.reshape(-1, 2).max(axis=0) + 0.5
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    _curve_contour(ax, result.scenario["resolved"]["curve_expr"], (lo[0], hi[0], lo[1], hi[1]))
    colors = plt.cm.tab20(np.linspace(0, 1, max(position.shape[1], 2)))
    for i in range(position.shape[1]):
        c = colors[i % len(colors)]
        ax.plot(position[:, i, 0], position[:, i, 1], color=c, lw=0.9)
        ax.plot(position[0, i, 0], position[0, i, 1], "o", mfc="none", color=c, ms=6)
        ax.add_patch(plt.Circle(position[-1, i], radius, color=c, alpha=0.6))
    m = result.metrics
    ax.set_title(f"{m['robots']} robots, {m['mode']}: collisions {m['collisions']}, W(t_f) = {m['W_final']:.3g}")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    return _save(fig, path)


def plot_W(result: "RunResult", path: Path) -> Path:
    """The convergence function W(t) (5.7), log scale (Fig. 5.9a)."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    ax.semilogy(result.t, np.maximum(result.W, 1e-12))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("W")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_solve_times(result: "RunResult", path: Path) -> Path:
    """Solve time per MPC cycle (Fig. 5.9b): median and max over that cycle's local solves."""
    solves = result.solves
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    if solves and len(solves["time_s"]):
        cycles = solves["cycle"]
        times_ms = solves["time_s"] * 1e3
        order = np.argsort(cycles, kind="stable")
        cycles, times_ms = cycles[order], times_ms[order]
        unique, starts = np.unique(cycles, return_index=True)
        groups = np.split(times_ms, starts[1:])
        t = result.t[unique]
        if max(len(g) for g in groups) == 1:  # centralized: one problem per cycle
            ax.plot(t, [g[0] for g in groups], color="tab:blue", lw=1.0, label="solve")
        else:
            ax.plot(t, [g.max() for g in groups], color="tab:red", lw=0.8, label="max of the cycle's local solves")
            ax.plot(t, [np.median(g) for g in groups], color="tab:blue", lw=1.0, label="median")
        failed = ~solves["success"][order]
        if failed.any():
            ax.plot(result.t[cycles[failed]], times_ms[failed], "kx", ms=4, label="failed")
        ax.legend()
    ax.set_xlabel("t [s]")
    ax.set_ylabel("solve time [ms]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_theta(result: "RunResult", path: Path) -> Path:
    """Applied parameters theta_1, theta_2 of every robot (Fig. 5.16b)."""
    theta = result.arrays["theta"]
    t = result.t[:-1]
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 4.8), sharex=True)
    for k, ax in enumerate(axes):
        ax.plot(t, theta[:, :, k], lw=0.7)
        ax.set_ylabel(f"theta_{k + 1}")
        ax.set_ylim(-1.1, 1.1)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_run(result: "RunResult", directory: Path) -> list[Path]:
    return [
        plot_trajectories(result, directory / "trajectories.png"),
        plot_W(result, directory / "W.png"),
        plot_solve_times(result, directory / "solve_time.png"),
        plot_theta(result, directory / "theta.png"),
    ]


def boxplot_groups(groups: Sequence[tuple[str, np.ndarray]], ylabel: str, path: Path, log: bool = False, title: str = "") -> Path:
    """One box per (label, values) group (Figs. 5.12/5.14)."""
    fig, ax = plt.subplots(figsize=(max(6.4, 0.9 * len(groups) + 2), 4.2))
    labels = [label for label, _ in groups]
    data = [np.asarray(values, dtype=float) for _, values in groups]
    ax.boxplot(data, tick_labels=labels, showfliers=True)
    if log:
        ax.set_yscale("log")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.tick_params(axis="x", rotation=35)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)
