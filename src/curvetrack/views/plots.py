"""Figures of a run (Figs. 5.8, 5.9, 5.16) and of a sweep (Figs. 5.12, 5.14).

Plotting lives here, apart from the numerics: the functions draw what a run holds (its
arrays, settings and metrics) and import nothing of the experiments; each scenario kind calls
the ones it needs. Everything uses matplotlib's Agg backend so that it works headless.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator  # noqa: E402

from curvetrack.curves.planar import curve_from_expression  # noqa: E402
from curvetrack.curves.spatial import SpaceCurve, space_curve_from_expressions  # noqa: E402
from curvetrack.storage import atomic_path  # noqa: E402
from curvetrack.views.parallel import draw_figures  # noqa: E402

__all__ = ["plot_run", "plot_trajectories", "plot_W", "plot_solve_times", "plot_theta", "boxplot_groups",
           "boxplot_grouped",
           "plot_cascade_run", "plot_tracking_run", "curve_points_3d", "plot_pareto"]


class RunResult(Protocol):
    """What the figures read of a run (:class:`curvetrack.experiments.result.RunResult` is one):
    its scenario (scenario.json), typed metrics and arrays."""

    scenario: dict
    metrics: object
    arrays: dict
    solves: dict
    t: np.ndarray
    position: np.ndarray
    W: np.ndarray


def _g(value, spec: str = ".3g") -> str:
    return "-" if value is None else format(value, spec)


def _save(fig, path: Path, margins: dict | None = None) -> Path:
    """Write the figure atomically (a reader never sees half a PNG) and close it. ``margins``
    (``subplots_adjust``'s) in place of ``tight_layout``, which draws every text once more to
    measure it: for the figures every cascade run draws (a third of their time)."""
    path = Path(path)
    try:
        if margins is not None:
            fig.subplots_adjust(**margins)
        else:
            fig.tight_layout()
        kind = path.suffix.lstrip(".") or "png"
        # zlib level 4, not Pillow's 6: a tenth of a figure's time for 4 % more bytes
        extra = {"pil_kwargs": {"compress_level": 4}} if kind == "png" else {}
        with atomic_path(path) as temporary:
            fig.savefig(temporary, dpi=110, format=kind, **extra)
    finally:
        plt.close(fig)
    return path


def contour_lines(expr: str, bounds: tuple[float, float, float, float], resolution: int = 300) -> list[np.ndarray]:
    """The zero set of alpha(x, y) = ``expr`` inside ``bounds`` as (M, 2) polylines."""
    curve = curve_from_expression(expr)
    xs = np.linspace(bounds[0], bounds[1], resolution)
    ys = np.linspace(bounds[2], bounds[3], resolution)
    alpha = curve.alpha(np.stack(np.meshgrid(xs, ys), axis=-1))
    fig, ax = plt.subplots()
    try:
        segments = ax.contour(xs, ys, alpha, levels=[0.0]).allsegs[0]
    finally:
        plt.close(fig)
    return [np.asarray(segment) for segment in segments if len(segment) > 1]


def curve_distance(expr: str, positions: np.ndarray) -> np.ndarray:
    """The first-order distance |alpha| / |grad alpha| [m] of ``positions`` (..., 2) to the curve
    alpha(x, y) = ``expr`` (nan where it is not finite)."""
    return curve_from_expression(expr).distance(positions)


def _curve_contour(ax, expr: str, bounds: tuple[float, float, float, float]) -> None:
    for line in contour_lines(expr, bounds):
        ax.plot(line[:, 0], line[:, 1], "k-", lw=1.5)


def obstacles_of(result: RunResult):
    """The run's obstacles rebuilt from its scenario (None without any)."""
    from curvetrack.obstacles import ObstaclesSettings, ObstacleTable, build_obstacles

    tables = result.scenario.get("obstacle") or []
    if not tables:
        return None
    dim = 2 if result.scenario.get("kind", "dmpc") == "dmpc" else 3
    settings = ObstaclesSettings(sensing_range=(result.scenario.get("obstacles") or {}).get("sensing_range"))
    return build_obstacles([ObstacleTable.model_validate(t) for t in tables], settings, dim)


def draw_obstacles(ax, obstacles, times) -> None:
    """The obstacles on a planar axis (3-D ones: their footprint): filled where they are at the
    last of ``times``, a moving one also dashed where it started and its centre's path dotted."""
    if obstacles is None:
        return
    times = np.asarray(times, dtype=float)
    ends = obstacles.centres([times[0], times[-1]])
    path = obstacles.centres(np.linspace(times[0], times[-1], 200)) if obstacles.moving.any() else None
    for k in range(len(obstacles)):
        outline = obstacles.outline(k, ends[1, k])
        ax.fill(outline[:, 0], outline[:, 1], color="0.45", alpha=0.55, lw=0, zorder=1)
        ax.plot(outline[:, 0], outline[:, 1], color="0.25", lw=1.0, zorder=1)
        if obstacles.moving[k]:
            first = obstacles.outline(k, ends[0, k])
            ax.plot(first[:, 0], first[:, 1], color="0.25", lw=0.8, ls="--", zorder=1)
            ax.plot(path[:, k, 0], path[:, k, 1], color="0.25", lw=0.8, ls=":", zorder=1)
        ax.annotate(obstacles.names[k], ends[1, k, :2], fontsize=7, ha="center", va="center", color="white", zorder=2)


def plot_trajectories(result: RunResult, path: Path) -> Path:
    """Trajectories with the curve, start (o) and end (disc of the robot's radius) markers."""
    position = result.position
    radius = result.scenario["robots"]["radius"]
    lo = position.reshape(-1, 2).min(axis=0) - 0.5
    hi = position.reshape(-1, 2).max(axis=0) + 0.5
    obstacles = obstacles_of(result)
    if obstacles is not None:  # the obstacles in view too
        reach = np.array([b.extent for b in obstacles.bodies])[:, None]
        centres = obstacles.centres([result.t[0], result.t[-1]])[..., :2]
        lo, hi = np.minimum(lo, (centres - reach).min(axis=(0, 1))), np.maximum(hi, (centres + reach).max(axis=(0, 1)))
    fig, ax = plt.subplots(figsize=(6.4, 6.0))
    _curve_contour(ax, result.scenario["resolved"]["curve_expr"], (lo[0], hi[0], lo[1], hi[1]))
    draw_obstacles(ax, obstacles, result.t)
    colors = plt.cm.tab20(np.linspace(0, 1, max(position.shape[1], 2)))
    for i in range(position.shape[1]):
        c = colors[i % len(colors)]
        ax.plot(position[:, i, 0], position[:, i, 1], color=c, lw=0.9)
        ax.plot(position[0, i, 0], position[0, i, 1], "o", mfc="none", color=c, ms=6)
        ax.add_patch(plt.Circle(position[-1, i], radius, color=c, alpha=0.6))
    if "heading" in result.arrays:  # unicycles: where each one faces at the end
        psi = np.asarray(result.arrays["heading"], dtype=float)[-1]
        ax.quiver(position[-1, :, 0], position[-1, :, 1], np.cos(psi), np.sin(psi), angles="xy", scale_units="xy",
                  scale=1 / (1.6 * radius), width=0.004, color="k", zorder=3)
    m = result.metrics
    title = f"{m.robots} robots, {m.mode}: collisions {m.collisions}, W(t_f) = {_g(m.W_final)}"
    if m.min_obstacle_distance is not None:
        title += f"\nobstacle contacts {m.obstacle_collisions}, curve blocked {100 * m.curve_blocked:.0f} %"
    ax.set_title(title)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    return _save(fig, path)


WIDE_LOG_SPAN = 40  # decades beyond which a log axis gets explicit ticks (matplotlib's overflow past 1e308)


_SUPERSCRIPT = str.maketrans("-0123456789", "\u207b\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079")


def _decade(value: float, _position=None) -> str:
    """A log axis's major tick label, 10 with the exponent in superscript digits: what matplotlib
    writes in mathtext, whose parsing took a third of a W figure's time."""
    if not (np.isfinite(value) and value > 0):
        return ""
    exponent = np.log10(value)
    if abs(exponent - round(exponent)) > 1e-9:
        return f"{value:g}"
    return "10" + str(int(round(exponent))).translate(_SUPERSCRIPT)


def _log_axis(ax, values) -> None:
    """A log y axis for ``values`` (non-positive and non-finite ones left out). A run that diverges
    (W of 1e280 with the linear convergence function) spans hundreds of decades, where
    matplotlib's own log locator overflows: there the ticks are every k-th decade, at most nine."""
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(_decade))
    values = np.asarray(values, dtype=float).ravel()
    values = values[np.isfinite(values) & (values > 0)]
    if not len(values):
        return
    low, high = np.floor(np.log10(values.min())), np.ceil(np.log10(values.max()))
    if high - low > WIDE_LOG_SPAN:
        high = min(high, 307.0)
        ax.set_ylim(10.0**low, 10.0**high)
        step = int(np.ceil((high - low) / 8))
        ax.yaxis.set_major_locator(FixedLocator(10.0 ** np.arange(low, high + 1, step)))
        ax.yaxis.set_minor_locator(NullLocator())


def plot_W(result: RunResult, path: Path) -> Path:
    """The convergence function W(t) (5.7), log scale (Fig. 5.9a)."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    shown = np.maximum(result.W, 1e-12)
    ax.plot(result.t, shown)
    _log_axis(ax, shown)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("W")
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_solve_times(result: RunResult, path: Path) -> Path:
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


def plot_theta(result: RunResult, path: Path) -> Path:
    """Applied parameters theta_1, theta_2 of every robot (Fig. 5.16b)."""
    theta = result.arrays["theta"]
    t = result.t[:-1]
    count = theta.shape[1]
    bound = float(result.scenario.get("mpc", {}).get("theta_max", 1.0))
    fig, axes = plt.subplots(2, 1, figsize=(7.4, 4.8), sharex=True)
    colors = plt.cm.tab20(np.linspace(0, 1, max(count, 2)))  # the colours of trajectories.png
    for k, ax in enumerate(axes):
        for i in range(count):
            ax.plot(t, theta[:, i, k], lw=0.7, color=colors[i % len(colors)], label=f"robot {i}")
        ax.set_ylabel(f"theta_{k + 1}")
        ax.set_ylim(-1.1 * bound, 1.1 * bound)
        ax.grid(alpha=0.3)
    if count <= 20:
        axes[0].legend(fontsize=6, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    else:
        axes[0].set_title(f"{count} robots (colours as in trajectories.png)", fontsize=9)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_run(result: RunResult, directory: Path, processes: int | None = None) -> list[Path]:
    """Figures of a DMPC run: trajectories.png, W.png, solve_time.png, theta.png (``processes``:
    :func:`curvetrack.views.parallel.draw_figures`'s; the costs: the figures' relative drawing
    times for dmpc-distributed-small)."""
    return draw_figures([(directory / "trajectories.png", lambda p: plot_trajectories(result, p), 1.0),
                         (directory / "W.png", lambda p: plot_W(result, p), 1.0),
                         (directory / "solve_time.png", lambda p: plot_solve_times(result, p), 1.0),
                         (directory / "theta.png", lambda p: plot_theta(result, p), 1.3)], processes)


# -- cascade and tracking runs (Sec. 5.1) --------------------------------------------------------


def curve_points_3d(curve: SpaceCurve, t: float, bounds: tuple[float, float, float, float], resolution: int = 200):
    """Points of Gamma(t) (3.3) as (M, 3) polylines, one per branch inside ``bounds``: the zero
    contour of alpha1 on an xy grid, lifted onto alpha2 = 0 (:func:`curvetrack.curves.spatial.curve_points`)."""
    from curvetrack.curves.spatial import curve_points

    return curve_points(curve, t, bounds, resolution)


def draw_obstacles_3d(ax, obstacles, t: float) -> None:
    """3-D obstacles at time t as translucent surfaces (sphere, cylinder, box)."""
    if obstacles is None:
        return
    centres = obstacles.centres([t])[0]
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(0, 1, 8))
    for k, body in enumerate(obstacles.bodies):
        c = centres[k]
        if body.shape == "sphere":
            phi = np.pi * v
            x, y, z = (c[0] + body.radius * np.cos(u) * np.sin(phi), c[1] + body.radius * np.sin(u) * np.sin(phi),
                       c[2] + body.radius * np.cos(phi))
        elif body.shape == "cylinder":
            x, y = c[0] + body.radius * np.cos(u), c[1] + body.radius * np.sin(u)
            z = c[2] + body.half[2] * (2 * v - 1)
        else:
            square = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]], dtype=float)
            edge = np.interp(np.linspace(0, 4, 24), np.arange(5), np.arange(5))
            ring = np.stack([np.interp(edge, np.arange(5), square[:, 0]), np.interp(edge, np.arange(5), square[:, 1])])
            x = c[0] + body.half[0] * np.tile(ring[0], (8, 1))
            y = c[1] + body.half[1] * np.tile(ring[1], (8, 1))
            z = c[2] + body.half[2] * (2 * v - 1)
        ax.plot_surface(x, y, z, color="0.45", alpha=0.35, linewidth=0)


def _quad_trajectories(result: RunResult, path: Path, draw_target, title: str) -> Path:
    """3-D trajectories (Figs. 5.1, 5.6a/c/e) over what ``draw_target(ax)`` draws (the curve, the reference)."""
    position = result.position
    fig = plt.figure(figsize=(7.0, 6.0))
    ax = fig.add_subplot(projection="3d")
    draw_target(ax)
    draw_obstacles_3d(ax, obstacles_of(result), float(result.t[-1]) if len(result.t) else 0.0)
    colors = plt.cm.tab10(np.linspace(0, 1, 10))[np.arange(position.shape[1]) % 10]
    for i in range(position.shape[1]):
        ax.plot(position[:, i, 0], position[:, i, 1], position[:, i, 2], color=colors[i], lw=0.9)
    if position.shape[1]:  # the starts and the ends, each one collection (a 3-D collection per point was slow)
        ax.scatter(*position[0].T, color=colors, marker="o", s=16, depthshade=False)
        ax.scatter(*position[-1].T, color=colors, marker="s", s=22, depthshade=False)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(title, fontsize=10)
    if ax.get_legend_handles_labels()[0]:  # the curve may lie outside a far-flung view
        ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path, {"left": 0.02, "right": 0.95, "bottom": 0.04, "top": 0.95})


def _curve_at_both_ends(result: RunResult):
    """Draws Gamma at t = 0 (dotted) and t_f (solid) around the vehicles."""

    def draw(ax):
        curve = space_curve_from_expressions(result.scenario["curve"]["alpha1"], result.scenario["curve"]["alpha2"])
        flat = result.position.reshape(-1, 3)
        lo, hi = flat.min(axis=0) - 1.0, flat.max(axis=0) + 1.0
        for t, style, label in ((result.t[0], ":", "curve at t = 0"), (result.t[-1], "-", "curve at t_f")):
            for k, line in enumerate(curve_points_3d(curve, float(t), (lo[0], hi[0], lo[1], hi[1]))):
                ax.plot(line[:, 0], line[:, 1], line[:, 2], "k" + style, lw=1.4, label=label if k == 0 else None)

    return draw


def _reference(result: RunResult):
    def draw(ax):
        ref = result.arrays["reference_position"][:, 0]
        ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1.2, label="reference")

    return draw


def _quad_W(result: RunResult, path: Path) -> Path:
    """W(t) (3.12) and the closest pair distance (Figs. 5.6b/d/f)."""
    fig, axes = plt.subplots(2, 1, figsize=(6.4, 5.0), sharex=True)
    shown = np.maximum(result.W, 1e-12)
    axes[0].plot(result.t, shown)
    _log_axis(axes[0], shown)
    axes[0].set_ylabel("W")
    axes[0].grid(alpha=0.3, which="both")
    radius = result.scenario["robots"]["radius"]
    distance = result.arrays["min_pair_distance"]
    if np.isfinite(distance).any():
        axes[1].plot(result.t, distance, lw=0.9, label="closest pair")
        axes[1].axhline(2 * radius, color="tab:red", lw=1.0, ls="--", label="contact 2r")
        robots = result.scenario["robots"]
        axes[1].axhline(2 * robots["augmented_radius"], color="tab:orange", lw=0.8, ls=":", label="2 r~ (emergency stop)")
        axes[1].legend(fontsize=8)
    axes[1].set_ylabel("distance [m]")
    axes[1].set_xlabel("t [s]")
    axes[1].grid(alpha=0.3)
    return _save(fig, path, {"left": 0.12, "right": 0.97, "bottom": 0.09, "top": 0.98, "hspace": 0.08})


def _quad_states(result: RunResult, path: Path) -> Path:
    """x, y, z, psi against the reference (Fig. 5.2)."""
    position, reference = result.position[:, 0], result.arrays["reference_position"][:, 0]
    yaw, yaw_ref = np.unwrap(result.arrays["euler"][:, 0, 2]), np.unwrap(result.arrays["reference_yaw"][:, 0])
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 7.0), sharex=True)
    for k, (ax, label) in enumerate(zip(axes, ("x [m]", "y [m]", "z [m]"))):
        ax.plot(result.t, reference[:, k], "k--", lw=1.0, label="reference")
        ax.plot(result.t, position[:, k], lw=0.9, label="vehicle")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[3].plot(result.t, yaw_ref, "k--", lw=1.0)
    axes[3].plot(result.t, yaw, lw=0.9)
    axes[3].set_ylabel("psi [rad]")
    axes[3].grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def _quad_errors(result: RunResult, path: Path) -> Path:
    """Tracking error per axis (Fig. 5.3)."""
    error = result.position[:, 0] - result.arrays["reference_position"][:, 0]
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    for k, label in enumerate("xyz"):
        ax.plot(result.t, error[:, k], lw=0.8, label=f"e_{label}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("position error [m]")
    m = result.metrics
    steady = "-" if m.rms_position_error_steady_m is None else f"{m.rms_position_error_steady_m:.4f} m"
    ax.set_title(f"RMS {_g(m.rms_position_error_m, '.4f')} m; after {m.steady_from_s:g} s {steady}", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _quad_inputs(result: RunResult, path: Path) -> Path:
    """Applied thrust and torques after the rotor limits (Fig. 5.4), every vehicle."""
    thrust, torque = result.arrays["thrust"], result.arrays["torque"]
    fig, axes = plt.subplots(4, 1, figsize=(6.4, 7.0), sharex=True)
    axes[0].plot(result.t, thrust, lw=0.6)
    axes[0].set_ylabel("T [N]")
    for k, label in enumerate(("tau_phi [N m]", "tau_theta [N m]", "tau_psi [N m]")):
        axes[k + 1].plot(result.t, torque[:, :, k], lw=0.6)
        axes[k + 1].set_ylabel(label)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path, {"left": 0.14, "right": 0.97, "bottom": 0.07, "top": 0.98, "hspace": 0.1})


def plot_cascade_run(result: RunResult, directory: Path, processes: int | None = None) -> list[Path]:
    """Figures of a cascade run: trajectories_3d.png (the curve at t = 0 and t_f), W.png, inputs.png
    (``processes``: :func:`curvetrack.views.parallel.draw_figures`'s; the costs: the figures'
    relative drawing times for quad-8)."""
    m = result.metrics
    title = f"{m.robots} quadrotors: collisions {m.collisions}, W(t_f) = {_g(m.W_final)}"
    return draw_figures([(directory / "trajectories_3d.png",
                          lambda p: _quad_trajectories(result, p, _curve_at_both_ends(result), title), 1.0),
                         (directory / "W.png", lambda p: _quad_W(result, p), 1.0),
                         (directory / "inputs.png", lambda p: _quad_inputs(result, p), 2.0)], processes)


def plot_tracking_run(result: RunResult, directory: Path, processes: int | None = None) -> list[Path]:
    """Figures of a tracking run: trajectories_3d.png (with the reference), states.png,
    tracking_error.png, inputs.png (``processes``: :func:`curvetrack.views.parallel.draw_figures`'s; the
    costs: the figures' relative drawing times for quad-figure-eight)."""
    m = result.metrics
    title = f"tracking ({'robust' if m.robust else 'nominal'}): RMS error {_g(m.rms_position_error_m, '.3f')} m"
    return draw_figures([(directory / "trajectories_3d.png", lambda p: _quad_trajectories(result, p, _reference(result), title), 1.0),
                         (directory / "states.png", lambda p: _quad_states(result, p), 2.0),
                         (directory / "tracking_error.png", lambda p: _quad_errors(result, p), 1.1),
                         (directory / "inputs.png", lambda p: _quad_inputs(result, p), 1.4)], processes)


def boxplot_groups(groups: Sequence[tuple[str, np.ndarray]], ylabel: str, path: Path, log: bool = False, title: str = "") -> Path:
    """One box per (label, values) group (Figs. 5.12/5.14)."""
    fig, ax = plt.subplots(figsize=(max(6.4, 0.9 * len(groups) + 2), 4.2))
    labels = [label for label, _ in groups]
    data = [np.asarray(values, dtype=float) for _, values in groups]
    ax.boxplot(data, tick_labels=labels, showfliers=True)
    if log and any(np.any(values > 0) for values in data):  # a log axis needs a positive value
        _log_axis(ax, np.concatenate(data))
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.tick_params(axis="x", rotation=35)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def boxplot_grouped(boxes: Sequence[tuple[str, str, np.ndarray, str]], ylabel: str, path: Path, log: bool = False,
                    title: str = "", group_title: str = "", colour_title: str = "",
                    palette_order: Sequence[str] = ()) -> Path:
    """The dissertation's layout of Figs. 5.12/5.14: boxes (group, colour, values, note) side by
    side within each group (e.g. the horizon), one colour per second label (e.g. the scheme),
    with a legend; ``note`` (e.g. "3/15 collided") is written under its box. ``palette_order``:
    every label that may appear, so that a label has the same colour in every figure."""
    groups = list(dict.fromkeys(group for group, _, _, _ in boxes))
    colours = list(dict.fromkeys(colour for _, colour, _, _ in boxes))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    order = list(dict.fromkeys([*palette_order, *colours]))
    palette = [cycle[order.index(name) % len(cycle)] for name in colours]
    width = 0.8 / max(len(colours), 1)
    fig, ax = plt.subplots(figsize=(max(6.4, 0.45 * len(boxes) + 3) + 1.4 + 0.05 * max(map(len, colours), default=0), 4.4))
    positive = any(np.any(np.asarray(values) > 0) for _, _, values, _ in boxes)
    for group, colour, values, note in boxes:
        g, c = groups.index(group), colours.index(colour)
        x = g + (c - (len(colours) - 1) / 2) * width
        values = np.asarray(values, dtype=float)
        if len(values):
            art = ax.boxplot([values], positions=[x], widths=width * 0.85, patch_artist=True, showfliers=True,
                             manage_ticks=False)
            for patch in art["boxes"]:
                patch.set(facecolor=palette[c], alpha=0.55)
            for median in art["medians"]:
                median.set(color="black")
        if note:
            ax.annotate(note, (x, 0), xycoords=("data", "axes fraction"), xytext=(0, 3), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7)
    ax.set_xticks(range(len(groups)), groups)
    ax.set_xlim(-0.5, len(groups) - 0.5)
    if log and positive:
        _log_axis(ax, np.concatenate([np.asarray(values, dtype=float).ravel() for _, _, values, _ in boxes]))
    handles = [Patch(facecolor=palette[c], alpha=0.55, label=name) for c, name in enumerate(colours)]
    ax.legend(handles=handles, title=colour_title or None, fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_xlabel(group_title)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def plot_pareto(objectives: Sequence[str], rows: Sequence[Sequence[float]], front: set, chosen, path: Path) -> Path:
    """A tuning study's trials (``rows``: trial number, one value per objective, collisions): the
    first objective against each other one, feasible trials (no collision) in colour, the
    feasible Pareto front (``front``: trial numbers) joined, the ``chosen`` trial starred."""
    data = np.asarray(rows, dtype=float).reshape(len(rows), len(objectives) + 2)
    numbers, values, collided = data[:, 0].astype(int), data[:, 1:-1], data[:, -1] > 0
    others = list(range(1, len(objectives))) or [0]
    fig, axes = plt.subplots(1, len(others), figsize=(5.2 * len(others), 4.2), squeeze=False)
    on_front = np.isin(numbers, list(front))
    for ax, k in zip(axes[0], others):
        x, y = values[:, 0], values[:, k]
        ax.scatter(x[collided], y[collided], marker="x", color="0.6", label="collided (infeasible)")
        plain = ~collided & ~on_front
        ax.scatter(x[plain], y[plain], color="tab:blue", alpha=0.6, label="feasible")
        order = np.argsort(x[on_front])
        ax.plot(x[on_front][order], y[on_front][order], "o-", color="tab:red", label="Pareto front")
        if chosen is not None and chosen in numbers:
            c = int(np.nonzero(numbers == chosen)[0][0])
            ax.scatter([x[c]], [y[c]], marker="*", s=260, color="gold", edgecolor="black", zorder=5,
                       label=f"chosen (trial {chosen})")
        if objectives[k] == "W_final" and np.all(y > 0):
            ax.set_yscale("log")
        ax.set_xlabel(objectives[0])
        ax.set_ylabel(objectives[k])
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{len(rows)} trials")
    return _save(fig, path)
