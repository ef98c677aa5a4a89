"""One experiment interface: each scenario ``kind`` registers one object that knows its settings
model, how to build and simulate a run, what to measure, summarise and plot, and what a sweep
keeps of a trial and tabulates. The runner, :class:`~curvetrack.experiments.result.RunResult`,
the sweeps, the report and the CLI look the kind up here instead of branching on its name.

The built-in kinds (:mod:`curvetrack.experiments.dmpc`, :mod:`curvetrack.experiments.cascade`)
register themselves when :mod:`curvetrack.experiments` is imported; another kind drops in by
subclassing :class:`Experiment` and calling :func:`register`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Optional

import numpy as np
from pydantic import BaseModel

__all__ = ["Experiment", "Column", "BoxPlot", "register", "experiment_for", "kinds", "median", "number", "fmt",
           "trials_with", "configuration_name", "CONFIGURATION"]

Progress = Optional[Callable[[int, int], None]]
Stop = Optional[Callable[[], bool]]


@dataclass(frozen=True)
class Column:
    """A column of a table: its header and how to read it from a row (a dict)."""

    header: str
    value: Callable[[dict], Any]


@dataclass(frozen=True)
class BoxPlot:
    """A sweep figure per series, ``box_<name>_<series>.png``: one box per configuration of the
    values ``collect(rows, arrays)`` gives for its trials."""

    name: str
    label: str
    collect: Callable[[list[dict], list[dict]], np.ndarray]
    log: bool = True
    note: str = ""  # added to the title


def configuration_name(configuration: str) -> str:
    """A sweep configuration's directory name, for a table: "single exponential Δ=0.3"."""
    name = configuration.replace("series=", "").replace("_avoidance=", " ").replace("_horizon=", " Δ=")
    return name.replace("_", " ")


def number(text, spec: str) -> str:
    """A CSV cell (text, maybe empty) formatted as a number, "-" when empty."""
    return format(float(text), spec) if text not in ("", None) else "-"


def fmt(value, spec: str) -> str:
    """A value formatted, "-" for None."""
    return "-" if value is None else format(value, spec)


def trials_with(key: str, header: str) -> tuple[str, Callable[[dict], str]]:
    """A sweep report column "k/n": the configuration's trials counted in ``key`` of its trials done."""
    return header, lambda row: f"{row[key]}/{row['trials_done']}"


CONFIGURATION = ("configuration", lambda row: configuration_name(row["configuration"]))


def median(values) -> Optional[float]:
    """The median of the finite values, None if there is none."""
    array = np.asarray([v for v in values if v is not None], dtype=float)
    array = array[np.isfinite(array)]
    return float(np.median(array)) if len(array) else None


class Experiment:
    """What one scenario kind does; subclasses fill these in (see the built-in kinds)."""

    kind: ClassVar[str]
    settings: ClassVar[type[BaseModel]]
    # The run table of the report: (header, value from (run name, scenario.json, metrics.json)).
    report_columns: ClassVar[tuple[tuple[str, Callable[[str, dict, dict], Any]], ...]] = ()
    # The sweep table of the report: (header, text from a row of collisions.csv).
    sweep_report: ClassVar[tuple[tuple[str, Callable[[dict], str]], ...]] = ()
    sweep_boxes: ClassVar[tuple[BoxPlot, ...]] = ()

    # -- a run ------------------------------------------------------------------------------------
    def preflight(self, scenario) -> list[str]:
        """Refuse before anything is written what cannot run here (raise ``CompileError``);
        returns warnings to show (one line each), e.g. a fallback to a slower solver."""
        return []

    def estimate(self, scenario):
        """Peak memory and wall time the run will need, from the settings alone
        (:class:`~curvetrack.experiments.budget.Budget`); checked before anything is built."""
        from curvetrack.experiments.budget import Budget

        return Budget(0.0, 0.0, "scenario", "scenario")

    def build(self, scenario):
        """The simulation's configuration (built blocks) from validated settings."""
        raise NotImplementedError

    def simulate(self, scenario, config, progress: Progress = None, should_stop: Stop = None):
        """Run the configuration; returns a :class:`~curvetrack.sim.trace.Trace`."""
        raise NotImplementedError

    def measure(self, scenario, trace) -> dict:
        """``metrics.json``."""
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

    def summary(self, metrics: dict) -> str:
        """One line for the terminal."""
        raise NotImplementedError

    # The arrays of trajectory.npz its figures read, each with its leading (samples) axis.
    saved_arrays: ClassVar[tuple[str, ...]] = ("t", "position", "min_pair_distance")

    def check_saved(self, result) -> Optional[str]:
        """What is wrong with a loaded run (a damaged or foreign directory), None if nothing:
        the arrays the figures read are there, numeric and of consistent shapes, and the
        summary can be formed from metrics.json."""
        arrays = result.arrays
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
        try:
            self.summary(result.metrics)
        except (KeyError, TypeError, ValueError, AttributeError) as error:
            return f"metrics.json: damaged ({type(error).__name__}: {error})"
        return None

    # The function of curvetrack.plots that draws a run of this kind (imported when first needed:
    # matplotlib is slow to load and a run without figures never needs it).
    figures: ClassVar[str] = ""

    def plot(self, result, directory: Path) -> list[Path]:
        """Draw the run's figures into ``directory``; returns their paths."""
        from curvetrack import plots

        return getattr(plots, self.figures)(result, Path(directory))

    # -- sweeps -----------------------------------------------------------------------------------
    def trial_arrays(self, result) -> dict[str, np.ndarray]:
        """What a sweep keeps of a trial besides its metrics (``trial-NNNN.npz``)."""
        return {"t": result.t}

    def sweep_row(self, metrics: dict) -> dict:
        """A trial's row of ``results.csv`` (after the configuration, labels, trial and seed)."""
        raise NotImplementedError

    def sweep_summary(self, rows: list[dict], arrays: list[dict]) -> dict:
        """A configuration's row of ``collisions.csv`` from its trials' rows and arrays."""
        raise NotImplementedError

    def sweep_columns(self) -> tuple[Column, ...]:
        """The configuration table printed at the end of a sweep (reads sweep_summary rows)."""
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
