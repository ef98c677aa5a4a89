"""A run's result: trajectories, metrics, solver statistics; saves, loads and plots itself."""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["RunResult", "write_json_atomic", "write_npz_atomic"]

TRAJECTORY_KEYS = ("t", "position", "velocity", "theta", "W", "min_pair_distance", "neighbour_count",
                   # cascade and tracking runs (Sec. 5.1)
                   "euler", "reference_position", "reference_yaw", "thrust", "torque", "alpha")
SOLVE_KEYS = ("cycle", "robot", "iteration", "time_s", "success")


def _strict(value: Any) -> Any:
    """Non-finite floats become null: strict JSON has no NaN or Infinity."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: _strict(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(item) for item in value]
    return value


def write_json_atomic(path: Path, data: Any) -> None:
    """Write strict JSON so that a reader never sees half a file (temp file + rename)."""
    path = Path(path)
    with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False, suffix=".tmp", encoding="utf-8") as handle:
        json.dump(_strict(data), handle, indent=2, sort_keys=False, allow_nan=False)
        handle.write("\n")
    os.replace(handle.name, path)


def write_npz_atomic(path: Path, **arrays: np.ndarray) -> None:
    path = Path(path)
    with tempfile.NamedTemporaryFile("wb", dir=path.parent, delete=False, suffix=".tmp") as handle:
        np.savez_compressed(handle, **arrays)
    os.replace(handle.name, path)


@dataclass
class RunResult:
    """One simulation run.

    ``arrays`` holds ``t`` (T,), ``position`` (T, N, 2), ``velocity`` (T, N, 2), ``theta``
    (T-1, N, 2), ``W`` (T,), ``min_pair_distance`` (T,), ``neighbour_count`` (T-1, N); ``solves`` the per-local-solve records
    ``cycle, robot, iteration, time_s, success`` (S,); ``scenario`` the validated settings.
    """

    scenario: dict
    metrics: dict
    arrays: dict[str, np.ndarray]
    solves: dict[str, np.ndarray] = field(default_factory=dict)

    # -- convenience -----------------------------------------------------------------------
    @property
    def t(self) -> np.ndarray:
        return self.arrays["t"]

    @property
    def position(self) -> np.ndarray:
        return self.arrays["position"]

    @property
    def W(self) -> np.ndarray:
        return self.arrays["W"]

    @property
    def kind(self) -> str:
        return self.scenario.get("kind", "dmpc")

    def summary(self) -> str:
        m = self.metrics
        if self.kind in ("cascade", "tracking"):
            return self._quad_summary()
        median = m.get("solve_time_ms", {}).get("median")
        closest = "-" if m["min_pair_distance"] is None else f"{m['min_pair_distance']:.3f} m"
        solves = f"{m['solves']} solves" + (f" (median {median:.2f} ms, failures {m['solver_failures']})" if median is not None else "")
        return (
            f"{m['robots']} robots, {m['duration']:g} s ({m['mode']}, {m['solver']}): "
            f"collisions {m['collisions']}, min pair distance {closest}, W(t_f) {m['W_final']:.4g}, "
            f"{solves}, loop wall time {m['wall_time_s']:.1f} s"
        )

    def _quad_summary(self) -> str:
        m = self.metrics
        controller = ("robust" if m["robust"] else "nominal") + f" backstepping, acceleration {m['acceleration']}"
        if m.get("diverged_at_s") is not None:
            controller += f"; a vehicle was lost at t = {m['diverged_at_s']:g} s and the run stopped"
        speed = f"loop wall time {m['wall_time_s']:.1f} s ({m['real_time_factor']:.2f}x real time)" if m.get(
            "real_time_factor") else f"loop wall time {m['wall_time_s']:.1f} s"
        if self.kind == "tracking":
            steady = "-" if m["rms_position_error_steady_m"] is None else f"{m['rms_position_error_steady_m']:.4f} m"
            return (f"tracking, {m['duration']:g} s ({controller}): RMS position error {m['rms_position_error_m']:.4f} m "
                    f"(after {m['steady_from_s']:g} s: {steady}), max "
                    f"{m['max_position_error_m']:.3f} m, RMS yaw error {m['rms_yaw_error_rad']:.3f} rad, {speed}")
        closest = "-" if m["min_pair_distance"] is None else f"{m['min_pair_distance']:.3f} m"
        return (f"{m['robots']} quadrotors, {m['duration']:g} s ({controller}): collisions {m['collisions']}, "
                f"min pair distance {closest}, W(t_f) {m['W_final']:.4g}, {speed}")

    # -- persistence -------------------------------------------------------------------------
    def save(self, directory: str | Path, plots: bool = True) -> list[Path]:
        """Write metrics.json, trajectory.npz, solves.npz, scenario.json and (``plots``) the figures.

        Data first, figures last: a plotting problem never costs the numbers.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(directory / "trajectory.npz", **{k: self.arrays[k] for k in TRAJECTORY_KEYS if k in self.arrays})
        if self.solves:
            write_npz_atomic(directory / "solves.npz", **self.solves)
        write_json_atomic(directory / "scenario.json", self.scenario)
        write_json_atomic(directory / "metrics.json", self.metrics)
        written = [directory / name for name in ("metrics.json", "trajectory.npz", "solves.npz", "scenario.json")
                   if (directory / name).exists()]
        if plots:
            written += self.plot(directory)
        return written

    @classmethod
    def load(cls, directory: str | Path) -> "RunResult":
        directory = Path(directory)
        metrics = json.loads((directory / "metrics.json").read_text(encoding="utf-8"))
        scenario = json.loads((directory / "scenario.json").read_text(encoding="utf-8"))
        with np.load(directory / "trajectory.npz") as data:
            arrays = {k: data[k] for k in data.files}
        solves = {}
        if (directory / "solves.npz").exists():
            with np.load(directory / "solves.npz") as data:
                solves = {k: data[k] for k in data.files}
        return cls(scenario=scenario, metrics=metrics, arrays=arrays, solves=solves)

    def plot(self, directory: str | Path) -> list[Path]:
        """Draw the run's figures into ``directory``; returns their paths."""
        if self.kind in ("cascade", "tracking"):
            from curvetrack.plots import plot_quad_run

            return plot_quad_run(self, Path(directory))
        from curvetrack.plots import plot_run

        return plot_run(self, Path(directory))
