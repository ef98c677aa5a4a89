"""Animations of saved runs: an MP4 (the ffmpeg inside imageio-ffmpeg, no system install) or a
GIF (Pillow), by the output's extension.

Planar runs: the curve, each robot a disc of its radius with a trail of the last second,
coloured by its first-order distance to the curve |alpha| / |grad alpha| (or by theta_2),
neighbour links within range, the time and W(t) on screen, and a red ring on a pair from its
first contact. Cascade and tracking runs: a 3-D view with the moving curve (or the reference)
and the vehicles. A run of duration T gives round(T fps / speed) frames (at speed 1: duration x
fps); frame j shows the last sample at or before t = j speed / fps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Literal, Optional

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

from curvetrack.storage import atomic_path  # noqa: E402

__all__ = ["animate", "check_options", "AnimationError", "frame_times", "MAX_FRAMES"]

SIZE = (8.0, 6.0)  # inches, at DPI: 800 x 600 pixels (whole multiples of 8, as the encoder wants)
DPI = 100
TRAIL_S = 1.0


class AnimationError(ValueError):
    """Bad input to an animation (one line)."""


def frame_times(duration: float, fps: float, speed: float) -> np.ndarray:
    """The simulated times of the frames: 0, speed/fps, ... (round(duration fps / speed) of them)."""
    count = max(1, int(round(duration * fps / speed)))
    return np.minimum(np.arange(count) * speed / fps, duration)


MAX_FRAMES = 20000  # by default (--max-frames): 1000 s of video at 20 fps, some ten minutes to draw
GIF_FRAME_BYTES = 800 * 600 + 4096  # a GIF's frames are all held until it is written: one byte a pixel each


def check_options(target: Path, fps: float, speed: float, duration: Optional[float] = None,
                  max_frames: int = MAX_FRAMES, max_memory: Optional[float] = None) -> None:
    """:class:`AnimationError` (one line) for a frame rate or speed that is not positive, a file
    that is not .mp4 or .gif, and — given the run's ``duration`` — more frames than ``max_frames``
    or a GIF whose frames would need more than ``max_memory`` bytes: estimated before anything
    is drawn."""
    if not (np.isfinite(fps) and fps > 0):
        raise AnimationError(f"--fps: must be positive (got {fps:g})")
    if not (np.isfinite(speed) and speed > 0):
        raise AnimationError(f"--speed: must be positive (got {speed:g})")
    if Path(target).suffix.lower() not in (".mp4", ".gif"):
        raise AnimationError(f"--out: {Path(target).name}: give a .mp4 or .gif file")
    if duration is None:
        return
    frames = duration * fps / speed
    if not frames <= max_frames:  # also inf and nan
        raise AnimationError(f"--fps, --speed: {frames:.3g} frames ({duration:g} s of the run at {fps:g} fps and speed "
                             f"{speed:g}), over the limit of {max_frames} (--max-frames raises it)")
    need = frames * GIF_FRAME_BYTES
    if Path(target).suffix.lower() == ".gif" and max_memory is not None and need > max_memory:
        raise AnimationError(f"--out: a GIF of {frames:.0f} frames holds about {need / 2**30:.3g} GB in memory, over "
                             f"the limit of {max_memory / 2**30:.3g} GB (write .mp4, or lower --fps)")


def animate(result, target: Path, fps: float = 20.0, speed: float = 1.0,
            colour: Literal["distance", "theta"] = "distance", links: bool = True,
            progress: Optional[Callable[[int, int], None]] = None, max_frames: int = MAX_FRAMES,
            max_memory: Optional[float] = None) -> Path:
    """Write the animation of a loaded run (:class:`~curvetrack.experiments.result.RunResult`)
    to ``target`` (.mp4 or .gif), refused before any frame is drawn beyond ``max_frames`` (or a
    GIF beyond ``max_memory``: :func:`check_options`)."""
    target = Path(target)
    t = np.asarray(result.t, dtype=float)
    check_options(target, fps, speed, float(t[-1] - t[0]) if len(t) else 0.0, max_frames, max_memory)
    times = frame_times(float(t[-1] - t[0]), fps, speed) + t[0]
    samples = np.clip(np.searchsorted(t, times + 1e-9, side="right") - 1, 0, len(t) - 1)
    scene = (_Planar if result.position.shape[2] == 2 else _Spatial)(result, colour, links)
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as temporary:
        if target.suffix.lower() == ".gif":
            images = []
            for j, k in enumerate(samples):
                images.append(_pillow(scene.frame(int(k))))
                if progress is not None:
                    progress(j + 1, len(samples))
            images[0].save(temporary, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps,
                           loop=0)
        else:
            import imageio_ffmpeg

            writer = imageio_ffmpeg.write_frames(str(temporary), scene.size, fps=fps, macro_block_size=8,
                                                 output_params=["-f", "mp4"], ffmpeg_log_level="error")
            writer.send(None)
            try:
                for j, k in enumerate(samples):
                    writer.send(scene.frame(int(k)))
                    if progress is not None:
                        progress(j + 1, len(samples))
            finally:
                writer.close()
    scene.close()
    return target


def _pillow(rgb: np.ndarray):
    from PIL import Image

    return Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE, colors=128)


class _Scene:
    def __init__(self, result, colour: str, links: bool):
        self.result, self.colour, self.links = result, colour, links
        robots = result.scenario.get("robots", {})
        self.radius = float(robots.get("radius", 0.3))
        self.range = float(robots.get("range", 0.0) or 0.0)
        self.position = np.asarray(result.position, dtype=float)
        self.t = np.asarray(result.t, dtype=float)
        self.W = np.asarray(result.arrays["W"], dtype=float) if "W" in result.arrays else None
        self.contacts = {tuple(p): result.metrics.first_contact_s.get(f"{p[0]}-{p[1]}", 0.0)
                         for p in result.metrics.collision_pairs}
        self.trail = max(1, int(round(TRAIL_S / max(np.median(np.diff(self.t)) if len(self.t) > 1 else 1.0, 1e-9))))
        finite = self.position[np.isfinite(self.position).all(axis=2)]
        self.lo, self.hi = finite.min(axis=0) - 1.0, finite.max(axis=0) + 1.0
        self.fig = plt.figure(figsize=SIZE, dpi=DPI)
        self.size = (int(SIZE[0] * DPI), int(SIZE[1] * DPI))

    def rgb(self) -> np.ndarray:
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def title(self, k: int) -> str:
        w = f"   W = {self.W[k]:.4g}" if self.W is not None and np.isfinite(self.W[k]) else ""
        return f"t = {self.t[k]:.2f} s{w}"

    def close(self) -> None:
        plt.close(self.fig)


class _Planar(_Scene):
    def __init__(self, result, colour, links):
        super().__init__(result, colour, links)
        from curvetrack.views.plots import contour_lines, curve_distance

        ax = self.ax = self.fig.add_subplot()
        expr = result.scenario.get("resolved", {}).get("curve_expr")
        self.value = np.zeros(self.position.shape[:2])
        if expr:
            for line in contour_lines(expr, (self.lo[0], self.hi[0], self.lo[1], self.hi[1])):
                ax.plot(line[:, 0], line[:, 1], "k-", lw=1.4)
            if colour == "distance":
                self.value = curve_distance(expr, self.position)
        if colour == "theta" and "theta" in result.arrays:
            theta = np.asarray(result.arrays["theta"], dtype=float)[..., 1]
            self.value = np.vstack([theta, theta[-1:]])[: len(self.t)]
        self.cmap = plt.get_cmap("viridis_r" if colour == "distance" else "coolwarm")
        self.scale = 1.5 if colour == "distance" else 1.0
        self.signed = colour != "distance"
        n = self.position.shape[1]
        self.discs = [plt.Circle((0, 0), self.radius, alpha=0.8) for _ in range(n)]
        for disc in self.discs:
            ax.add_patch(disc)
        self.trails = [ax.plot([], [], lw=1.0, alpha=0.5)[0] for _ in range(n)]
        self.heading = np.asarray(result.arrays["heading"], dtype=float) if "heading" in result.arrays else None
        self.heading_lines = LineCollection([], colors="k", linewidths=1.6, zorder=3)  # unicycles: the way they face
        ax.add_collection(self.heading_lines)
        self.link_lines = LineCollection([], colors=(0.2, 0.35, 0.8, 0.35), linewidths=0.8)
        ax.add_collection(self.link_lines)
        self.rings = {pair: plt.Circle((0, 0), 1.4 * self.radius, fill=False, ec="red", lw=2.0, visible=False)
                      for pair in self.contacts}
        for ring in self.rings.values():
            ax.add_patch(ring)
        from curvetrack.views.plots import obstacles_of

        self.obstacles = obstacles_of(result)
        self.obstacle_centres = None if self.obstacles is None else self.obstacles.centres(self.t)  # (T, O, 2)
        self.obstacle_patches = []
        if self.obstacles is not None:  # where each is at every frame (moving ones move)
            for k in range(len(self.obstacles)):
                patch = plt.Polygon(self.obstacles.outline(k, self.obstacle_centres[0, k]), closed=True, fc="0.45",
                                    ec="0.2", alpha=0.6, zorder=1)
                ax.add_patch(patch)
                self.obstacle_patches.append(patch)
            reach = max(b.extent for b in self.obstacles.bodies)
            self.lo = np.minimum(self.lo, self.obstacle_centres.min(axis=(0, 1)) - reach)
            self.hi = np.maximum(self.hi, self.obstacle_centres.max(axis=(0, 1)) + reach)
        ax.set_xlim(self.lo[0], self.hi[0])
        ax.set_ylim(self.lo[1], self.hi[1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.25)
        label = ("distance to the curve (yellow: on it, purple: 1.5 m or more)" if colour == "distance"
                 else "theta_2 (blue: -1, red: +1)")
        self.text = ax.set_title("", fontsize=11)
        self.fig.text(0.01, 0.01, f"colour: {label}", fontsize=8, color="0.4")
        self.fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.93)

    def frame(self, k: int) -> np.ndarray:
        p = self.position[k]
        for m, patch in enumerate(self.obstacle_patches):
            patch.set_xy(self.obstacles.outline(m, self.obstacle_centres[k, m]))
        for i, disc in enumerate(self.discs):
            ok = bool(np.all(np.isfinite(p[i])))
            disc.set_visible(ok)
            if ok:
                disc.center = (p[i, 0], p[i, 1])
                value = self.value[min(k, len(self.value) - 1), i]
                shade = (value + 1) / 2 if self.signed else abs(value) / self.scale
                disc.set_color(self.cmap(float(np.clip(shade, 0, 1)) if np.isfinite(value) else 0.5))
            tail = self.position[max(0, k - self.trail): k + 1, i]
            self.trails[i].set_data(tail[:, 0], tail[:, 1])
            self.trails[i].set_color(disc.get_facecolor())
        if self.heading is not None:
            psi = self.heading[min(k, len(self.heading) - 1)]
            tips = p + 1.2 * self.radius * np.column_stack([np.cos(psi), np.sin(psi)])
            self.heading_lines.set_segments(np.stack([p, tips], axis=1))
        if self.links and self.range > 0:
            d = np.linalg.norm(p[:, None] - p[None], axis=-1)
            rows, cols = np.nonzero(np.triu(d <= self.range, 1))
            self.link_lines.set_segments(np.stack([p[rows], p[cols]], axis=1))
        for (i, j), ring in self.rings.items():  # in contact now, or within a second of the first contact
            since = self.t[k] - self.contacts[(i, j)]
            ring.set_visible(bool(np.linalg.norm(p[i] - p[j]) < 2 * self.radius or -1e-9 <= since < 1.0))
            ring.center = tuple((p[i] + p[j]) / 2)
        self.text.set_text(self.title(k))
        return self.rgb()


class _Spatial(_Scene):
    def __init__(self, result, colour, links):
        super().__init__(result, colour, links)
        self.ax = self.fig.add_subplot(projection="3d")
        scenario = result.scenario
        self.curve, self.curve_times, self.curve_lines = None, np.zeros(1), []
        if "curve" in scenario and "alpha1" in scenario["curve"]:
            from curvetrack.curves.spatial import space_curve_from_expressions
            from curvetrack.views.html import CURVE_SAMPLES
            from curvetrack.views.plots import curve_points_3d

            curve = space_curve_from_expressions(scenario["curve"]["alpha1"], scenario["curve"]["alpha2"])
            self.curve_times = np.linspace(self.t[0], self.t[-1], CURVE_SAMPLES)
            box = (self.lo[0], self.hi[0], self.lo[1], self.hi[1])
            self.curve_lines = [curve_points_3d(curve, float(s), box, resolution=160) for s in self.curve_times]
        elif "reference_position" in result.arrays:
            reference = np.asarray(result.arrays["reference_position"], dtype=float)
            for i in range(reference.shape[1]):
                self.ax.plot(reference[:, i, 0], reference[:, i, 1], reference[:, i, 2], "k--", lw=1.0)
        self.drawn_curve = []
        from curvetrack.views.plots import draw_obstacles_3d, obstacles_of

        obstacles = obstacles_of(result)
        self.obstacles, self.drawn_obstacles = obstacles, None
        if obstacles is not None and not obstacles.moving.any():
            draw_obstacles_3d(self.ax, obstacles, 0.0)  # static: drawn once
        n = self.position.shape[1]
        colours = plt.get_cmap("tab10")(np.arange(n) % 10)
        self.points = self.ax.scatter(self.position[0, :, 0], self.position[0, :, 1], self.position[0, :, 2],
                                      c=colours, s=40, depthshade=False)
        self.trails = [self.ax.plot([], [], [], color=colours[i], lw=1.0)[0] for i in range(n)]
        self.ax.set_xlim(self.lo[0], self.hi[0])
        self.ax.set_ylim(self.lo[1], self.hi[1])
        self.ax.set_zlim(self.lo[2], self.hi[2])
        self.ax.set_xlabel("x [m]")
        self.ax.set_ylabel("y [m]")
        self.ax.set_zlabel("z [m]")
        self.text = self.ax.set_title("", fontsize=11)

    def frame(self, k: int) -> np.ndarray:
        from curvetrack.views.plots import draw_obstacles_3d

        if self.curve_lines:
            index = int(np.argmin(np.abs(self.curve_times - self.t[k])))
            if index != getattr(self, "_index", None):
                for line in self.drawn_curve:
                    line.remove()
                self.drawn_curve = [self.ax.plot(s[:, 0], s[:, 1], s[:, 2], "k-", lw=1.2)[0]
                                    for s in self.curve_lines[index]]
                self._index = index
        if self.obstacles is not None and self.obstacles.moving.any():  # moving ones where they are now
            if self.drawn_obstacles is not None:
                for surface in self.drawn_obstacles:
                    surface.remove()
            before = list(self.ax.collections)
            draw_obstacles_3d(self.ax, self.obstacles, float(self.t[k]))
            self.drawn_obstacles = [c for c in self.ax.collections if c not in before]
        p = self.position[k]
        self.points._offsets3d = (p[:, 0], p[:, 1], p[:, 2])
        for i, trail in enumerate(self.trails):
            tail = self.position[max(0, k - self.trail): k + 1, i]
            trail.set_data(tail[:, 0], tail[:, 1])
            trail.set_3d_properties(tail[:, 2])
        self.text.set_text(self.title(k))
        return self.rgb()
