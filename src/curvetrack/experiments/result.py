"""A run's result: trajectories, metrics, solver statistics; saves, loads and plots itself."""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from curvetrack.experiments.kind import experiment_for
from curvetrack.storage import remove_stale_temporaries, write_json_atomic, write_npz_atomic

__all__ = ["RunResult", "RunDirectoryError", "write_json_atomic", "write_npz_atomic", "DATA_FILES", "FIGURE_FILES"]

DATA_FILES = ("metrics.json", "trajectory.npz", "solves.npz", "scenario.json")
# Every figure any kind draws: a save removes those it did not draw (a directory reused across
# kinds, or with --no-plots, keeps no figure of an earlier run).
FIGURE_FILES = ("trajectories.png", "W.png", "solve_time.png", "theta.png", "trajectories_3d.png", "inputs.png",
                "states.png", "tracking_error.png")


class RunDirectoryError(ValueError):
    """A directory that is not a readable run; ``str(error)`` is one line saying why."""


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
        remove_stale_temporaries(directory)
        write_npz_atomic(directory / "trajectory.npz", **self.arrays)
        if self.solves:
            write_npz_atomic(directory / "solves.npz", **self.solves)
        write_json_atomic(directory / "scenario.json", self.scenario)
        write_json_atomic(directory / "metrics.json", self.metrics)
        written = [directory / name for name in DATA_FILES if name != "solves.npz" or self.solves]
        if plots:
            written += self.plot(directory)
        for name in (*FIGURE_FILES, "solves.npz"):  # what an earlier run left and this one did not write
            stale = directory / name
            if stale not in written and stale.exists():
                stale.unlink()
        return written

    @classmethod
    def load(cls, directory: str | Path) -> "RunResult":
        """Read a saved run; :class:`RunDirectoryError` (one line) for anything missing,
        damaged or foreign (no pickled objects are ever loaded)."""
        directory = Path(directory)
        if not directory.is_dir():
            raise RunDirectoryError(f"{directory}: not a directory")
        remove_stale_temporaries(directory)
        metrics = _read_json(directory / "metrics.json")
        scenario = _read_json(directory / "scenario.json")
        try:
            experiment = experiment_for(scenario.get("kind", "dmpc"))
        except ValueError as error:
            raise RunDirectoryError(f"{directory / 'scenario.json'}: {error}") from None
        arrays = _read_npz(directory / "trajectory.npz")
        solves = _read_npz(directory / "solves.npz") if (directory / "solves.npz").exists() else {}
        result = cls(scenario=scenario, metrics=metrics, arrays=arrays, solves=solves)
        problem = experiment.check_saved(result)
        if problem:
            raise RunDirectoryError(f"{directory}: {problem}")
        return result

    def plot(self, directory: str | Path) -> list[Path]:
        """Draw the run's figures (its kind's) into ``directory``; returns their paths."""
        return experiment_for(self.kind).plot(self, Path(directory))


def _read_json(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RunDirectoryError(f"{path}: missing (not a run directory?)") from None
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise RunDirectoryError(f"{path}: damaged ({type(error).__name__})") from None
    if not isinstance(data, dict):
        raise RunDirectoryError(f"{path}: damaged (not a JSON object)")
    return data


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        data = np.load(path, allow_pickle=False)
        if not isinstance(data, np.lib.npyio.NpzFile):
            raise ValueError("not an npz archive")
        with data:
            arrays = {key: data[key] for key in data.files}
    except FileNotFoundError:
        raise RunDirectoryError(f"{path}: missing (not a run directory?)") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as error:
        reason = "holds Python objects" if "pickle" in str(error) else str(error).split("\n")[0] or type(error).__name__
        raise RunDirectoryError(f"{path}: damaged ({reason})") from None
    for key, array in arrays.items():
        if array.dtype.kind not in "biuf":
            raise RunDirectoryError(f"{path}: damaged ({key} is not numeric)")
    return arrays
