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

from curvetrack.experiments.kind import experiment_for

__all__ = ["RunResult", "write_json_atomic", "write_npz_atomic"]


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
    """One simulation run of any kind: ``scenario`` the validated settings (with ``resolved``),
    ``metrics`` (metrics.json), ``arrays`` (trajectory.npz: ``t`` (T,), ``position`` (T, N, d),
    ``min_pair_distance`` (T,) and the kind's own), ``solves`` (solves.npz, DMPC: ``cycle, robot,
    iteration, time_s, success`` (S,)). Summary and figures are the kind's
    (:func:`~curvetrack.experiments.kind.experiment_for`).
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
        """One line: what the run's kind measures."""
        return experiment_for(self.kind).summary(self.metrics)

    # -- persistence -------------------------------------------------------------------------
    def save(self, directory: str | Path, plots: bool = True) -> list[Path]:
        """Write metrics.json, trajectory.npz, solves.npz, scenario.json and (``plots``) the figures.

        Data first, figures last: a plotting problem never costs the numbers.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        write_npz_atomic(directory / "trajectory.npz", **self.arrays)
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
        """Draw the run's figures (its kind's) into ``directory``; returns their paths."""
        return experiment_for(self.kind).plot(self, Path(directory))
