"""One experiment interface: each scenario ``kind`` registers one object that knows its settings
model, how to build and simulate a run, what to measure and summarise, which figures to draw,
and what a sweep keeps of a trial and tabulates. The runner, the result, the sweeps, the report
and the CLI look the kind up here instead of branching on its name.

The built-in kinds (:mod:`curvetrack.experiments.dmpc`, :mod:`curvetrack.experiments.cascade`)
register themselves when :mod:`curvetrack.experiments` is imported; another kind drops in by
subclassing :class:`Experiment` and calling :func:`register`.

A sweep's rows are typed too: :class:`Row` models, one per trial (``results.csv``, the kind's
``trial_row``) and one per configuration (``collisions.csv``, the kind's ``configuration_row``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict

from curvetrack.experiments.metrics import Metrics

__all__ = ["Experiment", "Column", "BoxPlot", "Row", "ConfigurationRow", "register", "experiment_for", "kinds", "median", "fmt",
           "share", "configuration_name"]

Progress = Optional[Callable[[int, int], None]]
Stop = Optional[Callable[[], bool]]


class Row(BaseModel):
    """A typed row of a sweep's CSV tables (empty cells read as None)."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    @classmethod
    def from_csv(cls, row: dict) -> "Row":
        return cls.model_validate({key: (None if value == "" else value) for key, value in row.items()})


class ConfigurationRow(Row):
    """What every kind's configuration row (collisions.csv) starts with."""

    configuration: str
    trials_done: int
    trials: int
    trials_with_collision: int = 0
    colliding_pairs: int = 0  # summed over the trials


@dataclass(frozen=True)
class Column:
    """A column of a table: its header and the text of a cell from a row (a typed :class:`Row`,
    or for a run table the run's name and result)."""

    header: str
    value: Callable[..., Any]


@dataclass(frozen=True)
class BoxPlot:
    """A sweep figure per series, ``box_<name>_<series>.png``: one box per configuration of the
    values ``collect(rows, arrays)`` gives for its trials (their typed rows and kept arrays)."""

    name: str
    label: str
    collect: Callable[[list, list[dict]], np.ndarray]
    log: bool = True
    note: str = ""  # added to the title


def configuration_name(configuration: str) -> str:
    """A sweep configuration's directory name, for a table: "single exponential Δ=0.3"."""
    name = configuration.replace("series=", "").replace("_avoidance=", " ").replace("_horizon=", " Δ=")
    return name.replace("_", " ")


def fmt(value, spec: str) -> str:
    """A number formatted, "-" for None (a value that is not there, or not finite in metrics.json)."""
    return "-" if value is None else format(value, spec)


def share(part, whole) -> str:
    """part / whole as a percentage, "-" when there is no whole."""
    return f"{part / whole:.1%}" if whole else "-"


def median(values) -> Optional[float]:
    """The median of the finite values, None if there is none."""
    array = np.asarray([v for v in values if v is not None], dtype=float)
    array = array[np.isfinite(array)]
    return float(np.median(array)) if len(array) else None


class Experiment:
    """What one scenario kind does; subclasses fill these in (see the built-in kinds)."""

    kind: ClassVar[str]
    settings: ClassVar[type[BaseModel]]
    metrics: ClassVar[type[Metrics]]
    trial_row: ClassVar[type[Row]]  # a trial's row of results.csv (after the configuration, labels, trial, seed)
    configuration_row: ClassVar[type[Row]]  # a configuration's row of collisions.csv
    # The table of runs (curvetrack report --markdown): Column(header, value(name, result)).
    run_columns: ClassVar[tuple[Column, ...]] = ()
    # The table of a sweep's configurations (the terminal, the report): Column(header, value(row)).
    configuration_columns: ClassVar[tuple[Column, ...]] = ()
    sweep_boxes: ClassVar[tuple[BoxPlot, ...]] = ()
    # The arrays of trajectory.npz its figures read, each with its leading (samples) axis.
    saved_arrays: ClassVar[tuple[str, ...]] = ("t", "position", "min_pair_distance")
    # The function of curvetrack.views.plots that draws a run of this kind (imported when first
    # needed: matplotlib is slow to load and a run without figures never needs it).
    figures: ClassVar[str] = ""

    # -- a run ------------------------------------------------------------------------------------
    def preflight(self, scenario) -> list[str]:
        """Refuse before anything is written what cannot run here (raise ``CompileError``);
        returns warnings to show (one line each), e.g. a fallback to a slower solver."""
        return []

    def estimate(self, scenario):
        """Peak memory and wall time the run will need, from the settings alone
        (:class:`~curvetrack.experiments.budget.Budget`); checked before anything is built."""
        raise NotImplementedError

    def build(self, scenario):
        """The simulation's configuration (built blocks) from validated settings."""
        raise NotImplementedError

    def simulate(self, scenario, config, progress: Progress = None, should_stop: Stop = None):
        """Run the configuration; returns a :class:`~curvetrack.sim.trace.Trace`."""
        raise NotImplementedError

    def measure(self, scenario, trace) -> Metrics:
        """``metrics.json``, typed."""
        raise NotImplementedError

    def arrays(self, trace) -> dict[str, np.ndarray]:
        """``trajectory.npz``."""
        raise NotImplementedError

    def solves(self, trace) -> dict[str, np.ndarray]:
        """``solves.npz`` (empty: not written)."""
        return {}

    def resolved(self, scenario, config) -> dict:
        """What was resolved from the settings (initial positions, ...), kept in scenario.json."""
        return {"initial_positions": np.asarray(config.initial_positions).tolist()}

    def summary(self, metrics) -> str:
        """One line for the terminal."""
        raise NotImplementedError

    def check_saved(self, arrays: dict[str, np.ndarray]) -> Optional[str]:
        """What is wrong with a loaded run's arrays (a damaged or foreign directory), None if
        nothing: the arrays the figures read are there, numeric and of consistent shapes."""
        missing = [key for key in self.saved_arrays if key not in arrays]
        if missing:
            return f"trajectory.npz: damaged (no {', '.join(missing)})"
        t, position = arrays["t"], arrays["position"]
        if t.ndim != 1 or len(t) == 0 or position.ndim != 3 or position.shape[0] != len(t) or position.shape[2] not in (2, 3):
            return f"trajectory.npz: damaged (t {t.shape} and position {position.shape} do not match)"
        if not np.all(np.isfinite(t)):
            return "trajectory.npz: damaged (non-finite times)"
        for key in self.saved_arrays:
            if arrays[key].ndim == 0 or arrays[key].shape[0] not in (len(t), len(t) - 1):
                samples = arrays[key].shape[0] if arrays[key].ndim else 0
                return f"trajectory.npz: damaged ({key} has {samples} samples, t {len(t)})"
        return None

    def plot(self, result, directory: Path, processes: Optional[int] = None) -> list[Path]:
        """Draw the run's figures into ``directory`` (by ``processes`` at once: default, the CPUs
        this process may use; :mod:`curvetrack.views.parallel`); returns their paths."""
        from curvetrack.views import plots

        return getattr(plots, self.figures)(result, Path(directory), processes)

    # -- sweeps -----------------------------------------------------------------------------------
    def trial_arrays(self, result) -> dict[str, np.ndarray]:
        """What a sweep keeps of a trial besides its metrics (``trial-NNNN.npz``)."""
        return {"t": result.t}

    def summarise(self, rows: list, arrays: list[dict]) -> dict:
        """A configuration's columns of ``collisions.csv`` (its ``configuration_row`` but the
        configuration's name and trial counts) from its trials' typed rows and arrays."""
        raise NotImplementedError


_REGISTRY: dict[str, Experiment] = {}


def register(experiment: Experiment) -> Experiment:
    """Make ``experiment`` the one for its ``kind``."""
    _REGISTRY[experiment.kind] = experiment
    return experiment


def experiment_for(kind: str) -> Experiment:
    """The registered experiment of ``kind``; ValueError for an unknown kind."""
    try:
        return _REGISTRY[kind]
    except KeyError:
        raise ValueError(f"unknown scenario kind {kind!r} (known: {', '.join(sorted(_REGISTRY))})") from None


def kinds() -> list[str]:
    return sorted(_REGISTRY)
