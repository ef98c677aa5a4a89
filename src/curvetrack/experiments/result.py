"""A run's result: trajectories, typed metrics, solver statistics; saves, loads, plots and
reports itself, and hands its trajectory to pandas."""

from __future__ import annotations

import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from curvetrack.experiments.kind import experiment_for
from curvetrack.experiments.metrics import Metrics
from curvetrack.params import FiniteFloat, NonNegativeFloat, PositiveFloat, Text
from curvetrack.storage import (
    OutputError,
    SaveError,
    Stage,
    foreign_entries,
    remove_stale_temporaries,
    unsaved_place,
    write_json_atomic,
    write_npz_atomic,
)

__all__ = ["RunResult", "RunDirectoryError", "DATA_FILES", "FIGURE_FILES", "RUN_FILES", "check_replaceable"]

DATA_FILES = ("metrics.json", "trajectory.npz", "solves.npz", "scenario.json")
# Every figure any kind draws: a save removes those it did not draw (a directory reused across
# kinds, or with --no-plots, keeps no figure of an earlier run).
FIGURE_FILES = ("trajectories.png", "W.png", "solve_time.png", "theta.png", "trajectories_3d.png", "inputs.png",
                "states.png", "tracking_error.png")
# Every file a run directory holds (a swarm's network.json, an animation of the run included):
# a run saved over a directory replaces these, and refuses (unless forced) one holding anything else.
RUN_FILES = (*DATA_FILES, *FIGURE_FILES, "report.html", "network.json", "animation.mp4", "animation.gif")


def check_replaceable(directory: str | Path, force: bool = False, key: str = "") -> None:
    """:class:`~curvetrack.storage.OutputError` (one line) for an existing directory that holds
    anything but a run's files, unless ``force``: saving a run there replaces it whole."""
    foreign = [] if force else foreign_entries(Path(directory), RUN_FILES)
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        where = f"{key} {directory}" if key else str(directory)
        raise OutputError(f"{where}: holds files that are not a run's ({shown}); a run replaces its directory whole: "
                          "give a new or empty directory, or --force to write the run's files among them")


# per-robot arrays' component names in the tidy frame (the rest are numbered: theta_1, theta_2)
_AXES = {"position": ("x", "y", "z"), "velocity": ("vx", "vy", "vz"), "reference_position": ("x_ref", "y_ref", "z_ref"),
         "euler": ("roll", "pitch", "yaw"), "torque": ("torque_x", "torque_y", "torque_z"),
         "alpha": ("alpha_1", "alpha_2")}


class RunDirectoryError(ValueError):
    """A directory that is not a readable run; ``str(error)`` is one line saying why."""


@dataclass
class RunResult:
    """One simulation run of any kind: ``scenario`` the validated settings (scenario.json, with
    ``resolved``), ``metrics`` (metrics.json, typed: :class:`~curvetrack.experiments.metrics.Metrics`),
    ``arrays`` (trajectory.npz: ``t`` (T,), ``position`` (T, N, d), ``min_pair_distance`` (T,) and
    the kind's own), ``solves`` (solves.npz, DMPC: ``cycle, robot, iteration, time_s, success``
    (S,)). Summary, figures and tables are the kind's
    (:func:`~curvetrack.experiments.kind.experiment_for`)."""

    scenario: dict
    metrics: Metrics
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
        return self.metrics.kind

    @property
    def experiment(self):
        return experiment_for(self.kind)

    def summary(self) -> str:
        """One line: what the run's kind measures."""
        return self.experiment.summary(self.metrics)

    def to_pandas(self):
        """The trajectory as a tidy :class:`pandas.DataFrame`: one row per sample and robot
        (columns ``t``, ``robot``, the position ``x, y[, z]``, the velocity ``vx, vy[, vz]``, then
        the kind's per-robot arrays — ``theta_1, theta_2``, ``neighbour_count``, ... — and the
        per-sample ones, ``W`` and ``min_pair_distance``, repeated for each robot). An array
        with one sample fewer than ``t`` (theta: applied from each sample to the next) is
        empty (NaN) at the last sample."""
        import pandas as pd

        t = np.asarray(self.t, dtype=float)
        samples, robots = len(t), self.position.shape[1]
        columns: dict[str, np.ndarray] = {"t": np.repeat(t, robots), "robot": np.tile(np.arange(robots), samples)}
        for key, array in self.arrays.items():
            array = np.asarray(array)
            if key == "t" or array.ndim == 0 or array.shape[0] not in (samples, samples - 1):
                continue
            if array.shape[0] == samples - 1:  # held from each sample to the next: nothing at the last
                pad = np.full((1,) + array.shape[1:], np.nan)
                array = np.concatenate([array.astype(float), pad])
            if array.ndim == 1:
                columns[key] = np.repeat(array, robots)
                continue
            if array.shape[1] != robots:
                continue
            flat = array.reshape(samples * robots, -1)
            names = _AXES.get(key, tuple(f"{key}_{k + 1}" for k in range(flat.shape[1])))
            if flat.shape[1] == 1:
                columns[key] = flat[:, 0]
            else:
                columns.update({name: flat[:, k] for k, name in zip(range(flat.shape[1]), names)})
        return pd.DataFrame(columns)

    # -- persistence -------------------------------------------------------------------------
    def save(self, directory: str | Path, plots: bool = True, extra: Optional[dict] = None, report: bool = False,
             force: bool = False, warn=None) -> list[Path]:
        """Write metrics.json, trajectory.npz, solves.npz, scenario.json, the ``extra`` JSON files
        ({name: data}, e.g. a swarm's network.json), (``plots``) the figures and (``report``)
        report.html into ``directory``, transactionally (:class:`~curvetrack.storage.Stage`):
        everything is written beside it first and moved into place whole, replacing a previous
        run; until then the directory is exactly as it was.

        A directory holding anything but a run's files is refused (OutputError) unless ``force``
        (then those files are kept, and the run's own replaced one by one).
        A figure or the report that fails for another reason than the disk costs a ``warn``-ing,
        never the numbers. A save that cannot complete (a full disk, an unwritable place) raises
        :class:`~curvetrack.storage.SaveError` in one line, the directory untouched and the data
        kept where it fits: complete beside it (``<name>.unsaved-<time>``), else in the
        temporary directory or the user's cache (its ``kept``), else in the error's ``payload``."""
        directory = Path(directory)
        extra = extra or {}
        if directory.exists() and not directory.is_dir():
            raise OutputError(f"{directory}: exists and is not a directory")
        check_replaceable(directory, force)
        remove_stale_temporaries(directory.parent)
        stage = Stage(directory, RUN_FILES + tuple(extra))
        try:  # not `with stage`: a failed save keeps what the stage holds (:meth:`_unsaved`)
            stage.open()
            names = self._write(stage.path, plots, extra, report, warn or (lambda _: None))
            stage.commit()
        except OSError as error:
            raise self._unsaved(directory, stage, extra, error) from None
        finally:
            stage.close()
        return [directory / name for name in names]

    def _data_names(self, extra: dict) -> list[str]:
        """The files that hold the run's data (without them nothing is saved)."""
        return [name for name in DATA_FILES if name != "solves.npz" or self.solves] + list(extra)

    def _write(self, directory: Path, plots: bool, extra: dict, report: bool, warn) -> list[str]:
        """Every file into ``directory`` (the stage), the data first; the names written."""
        write_npz_atomic(directory / "trajectory.npz", **self.arrays)
        if self.solves:
            write_npz_atomic(directory / "solves.npz", **self.solves)
        write_json_atomic(directory / "scenario.json", self.scenario)
        write_json_atomic(directory / "metrics.json", self.metrics.to_json())
        for name, data in extra.items():
            write_json_atomic(directory / name, data)
        names = self._data_names(extra)
        for wanted, what, draw in ((plots, "the figures", lambda: [p.name for p in self.plot(directory)]),
                                   (report, "report.html", lambda: [self.report(directory / "report.html").name])):
            if not wanted:
                continue
            try:
                names += draw()
            except OSError:
                raise
            except Exception as error:  # noqa: BLE001 - the numbers are saved; figures and page are views of them
                warn(f"{what} not written ({type(error).__name__}: {error})")
        return names

    def _unsaved(self, directory: Path, stage: Stage, extra: dict, error: OSError) -> SaveError:
        """Keep the finished data where it fits (see :meth:`save`); the one line that says where."""
        import shutil

        reason = error.strerror or str(error)
        before = "is as it was" if directory.exists() else "was not created"
        kept = None
        if stage.path.is_dir() and all((stage.path / name).is_file() for name in self._data_names(extra)):
            try:  # complete beside it, but for figures or the page: renaming needs no space
                token = stage.path.suffixes[-2][1:]  # the stage's random part: two failures in a second differ
                kept = stage.keep(f"{directory.name}.unsaved-{time.strftime('%Y%m%d-%H%M%S')}-{token}")
            except OSError:
                kept = None
        if kept is None:
            stage.discard()
            for place in unsaved_place(directory.name):
                try:
                    place.mkdir(parents=True)
                    self._write(place, False, extra, False, lambda _: None)
                    kept = place
                    break
                except OSError:
                    shutil.rmtree(place, ignore_errors=True)
        if kept is not None:
            return SaveError(f"cannot save the run in {directory} ({reason}): {directory} {before}; the run's data is "
                             f"saved in {kept} (move it where it belongs, or run 'curvetrack plot' on it)", kept,
                             target=directory)
        return SaveError(f"cannot save the run in {directory} ({reason}): {directory} {before}; the run's data fits "
                         f"nowhere (also tried {', '.join(str(p.parent) for p in unsaved_place(directory.name))})",
                         None, payload=self, target=directory)

    @classmethod
    def load(cls, directory: str | Path) -> "RunResult":
        """Read a saved run; :class:`RunDirectoryError` (one line) for anything missing,
        damaged or foreign (no pickled objects are ever loaded; every metric's type is checked)."""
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
        _check_scenario(scenario, directory / "scenario.json")
        arrays = _read_npz(directory / "trajectory.npz")
        solves = _read_npz(directory / "solves.npz") if (directory / "solves.npz").exists() else {}
        problem = experiment.check_saved(arrays)
        if problem:
            raise RunDirectoryError(f"{directory}: {problem}")
        try:
            typed = experiment.metrics.from_json(metrics)
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(part) for part in first["loc"])
            raise RunDirectoryError(f"{directory}: metrics.json: damaged ({where}: {first['msg'].lower()})") from None
        return cls(scenario=scenario, metrics=typed, arrays=arrays, solves=solves)

    def plot(self, directory: str | Path, processes: Optional[int] = None) -> list[Path]:
        """Draw the run's figures (its kind's) into ``directory``; returns their paths. ``processes``
        draw at once (default: ``CURVETRACK_FIGURE_PROCESSES``, else the CPUs this process may use;
        1: here, in order); the files are the same either way (:mod:`curvetrack.views.parallel`)."""
        return self.experiment.plot(self, Path(directory), processes)

    def report(self, out: str | Path, figures: Optional[str | Path] = None, max_bytes: Optional[int] = None) -> Path:
        """Write the run's self-contained HTML page (:mod:`curvetrack.views.html`) to ``out``,
        with the figures found in ``figures`` (default: ``out``'s directory), in at most
        ``max_bytes`` (default ``views.html.MAX_BYTES``, 20 MB: the player's frames decimated to fit)."""
        from curvetrack.views.html import MAX_BYTES, run_page

        out = Path(out)
        return run_page(self, out, Path(figures) if figures is not None else out.parent,
                        MAX_BYTES if max_bytes is None else int(max_bytes))

    def table_row(self, name: str) -> dict[str, str]:
        """The run as a row of its kind's table of runs (``curvetrack report --markdown``)."""
        return {column.header: str(column.value(name, self)) for column in self.experiment.run_columns}


def _check_scenario(scenario: dict, path: Path) -> None:
    """scenario.json is what the run was given: every setting valid, as a scenario file's would
    have to be (so that its names, expressions and numbers are what a run accepts), and its
    ``resolved`` values of their types."""
    from curvetrack.params import ScenarioError
    from curvetrack.scenario.load import validate

    try:
        validate({key: value for key, value in scenario.items() if key != "resolved"})
        _Resolved.model_validate_json(json.dumps(scenario.get("resolved", {})), strict=True)
    except ScenarioError as error:
        raise RunDirectoryError(f"{path}: damaged ({error})") from None
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(("resolved", *(str(part) for part in first["loc"])))
        raise RunDirectoryError(f"{path}: damaged ({where}: {first['msg'].lower()})") from None


class _Resolved(BaseModel):
    """What the kinds resolve from the settings (``Experiment.resolved``), by their keys (a key of
    another version is not read, so not checked)."""

    model_config = ConfigDict(extra="ignore")
    curve_expr: Optional[Text] = None
    initial_positions: Optional[list[Annotated[list[FiniteFloat], Field(min_length=2, max_length=3)]]] = None
    eps_e: Optional[PositiveFloat] = None
    noise_sigma_m: Optional[NonNegativeFloat] = None
    sigma: Optional[FiniteFloat] = None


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
