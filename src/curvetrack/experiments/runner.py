"""One entry point for every scenario kind: validated settings -> :class:`RunResult`, and a run
that saves what it finished (:func:`execute`, what ``curvetrack run`` and the swarm's world do)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

from pydantic import ValidationError

from curvetrack.experiments.budget import check_budget
from curvetrack.experiments.kind import experiment_for
from curvetrack.experiments.result import RunResult, check_replaceable
from curvetrack.params import ScenarioError
from curvetrack.storage import prepare_output

__all__ = ["prepare_scenario", "run_scenario", "result_of", "execute", "NothingFinished"]

Progress = Optional[Callable[[int, int], None]]
Stop = Optional[Callable[[], bool]]


class NothingFinished(Exception):
    """A run stopped before its first step finished: nothing to save, nothing was written."""


def prepare_scenario(settings, max_memory: Optional[float] = None, max_time: Optional[float] = None,
                     warn: Callable[[str], None] = lambda _: None):
    """Everything that can refuse a run, before it starts: the kind's preflight (e.g. the fast
    solver without a compiler), the memory and time estimate against the limits
    (:func:`~curvetrack.experiments.budget.check_budget`), and the build (which checks the
    curve at the resolved starts). Returns the built configuration for :func:`run_scenario`;
    ``warn`` gets the preflight's warnings (a fallback to a slower solver)."""
    return _prepare(settings, max_memory, max_time, warn)[1]


def _prepare(settings, max_memory, max_time, warn):
    """(the kind's experiment, the built configuration): :func:`prepare_scenario`."""
    experiment = experiment_for(settings.kind)
    for warning in experiment.preflight(settings) or ():
        warn(warning)
    check_budget(experiment.estimate(settings), max_memory, max_time)
    try:
        return experiment, experiment.build(settings)
    except ValidationError as error:  # a block's own rule on a value derived from the settings
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or error.title
        raise ScenarioError(f"scenario: the derived setting {error.title}.{where}: {first['msg'].lower()}") from None


def run_scenario(settings, progress: Progress = None, should_stop: Stop = None, config=None,
                 simulate=None) -> RunResult:
    """Run a scenario of any registered kind (``dmpc``, ``cascade``, ``tracking``): check and
    build it (:func:`prepare_scenario`, with the default limits) unless ``config`` is its built
    configuration, simulate (with the kind's simulator, or ``simulate(settings, config, progress,
    should_stop)``, e.g. a swarm's world), measure."""
    if config is None:
        experiment, config = _prepare(settings, None, None, lambda _: None)
    else:
        experiment = experiment_for(settings.kind)
    return _run(experiment, settings, config, progress, should_stop, simulate)


def result_of(settings, config, trace) -> RunResult:
    """The :class:`RunResult` of a trace of ``settings`` (built as ``config``), however it was run
    (in this process, or by a swarm's world)."""
    return _result(experiment_for(settings.kind), settings, config, trace)


def _run(experiment, settings, config, progress: Progress, should_stop: Stop, simulate) -> RunResult:
    """Simulate the built ``config`` (the kind's simulator, or ``simulate``) and measure the trace."""
    trace = (simulate or experiment.simulate)(settings, config, progress=progress, should_stop=should_stop)
    return _result(experiment, settings, config, trace)


def _result(experiment, settings, config, trace) -> RunResult:
    scenario = settings.model_dump(mode="json")
    scenario["resolved"] = experiment.resolved(settings, config)
    return RunResult(scenario=scenario, metrics=experiment.measure(settings, trace), arrays=experiment.arrays(trace),
                     solves=experiment.solves(trace))


def execute(settings, out: str | Path, plots: bool = True, report: bool = True, max_memory: Optional[float] = None,
            max_time: Optional[float] = None, warn: Callable[[str], None] = lambda _: None, progress: Progress = None,
            should_stop: Stop = None, saving: Callable[[], None] = lambda: None, simulate=None,
            extra: Optional[Callable[[], dict]] = None, force: bool = False) -> RunResult:
    """A whole run into the directory ``out``: refuse what cannot run before anything is written
    (``out`` checked — a place that cannot be written, a directory holding anything but a run's
    files unless ``force`` — then :func:`prepare_scenario`), run, then save what was finished,
    transactionally (:meth:`RunResult.save`): the data, ``extra()`` (more JSON files, by name),
    the figures (``plots``) and ``report.html`` (``report``; a figure or page that fails costs a
    ``warn``-ing, never the results), all moved into ``out`` at once, replacing a previous run.
    A save that cannot complete raises :class:`~curvetrack.storage.SaveError` with ``out`` as it
    was and the data kept elsewhere. ``saving()`` is called when the run ends and saving begins
    (a Ctrl-C is then only remembered). :class:`NothingFinished` when it stopped before its first
    step finished (nothing is written)."""
    directory = Path(prepare_output(out, create=False))  # checked now; save() creates it
    check_replaceable(directory, force, key="--out")
    experiment, config = _prepare(settings, max_memory, max_time, warn)
    result = _run(experiment, settings, config, progress, should_stop, simulate)
    saving()
    if result.metrics.interrupted and not result.metrics.duration:
        raise NothingFinished
    result.save(directory, plots=plots, extra=extra() if extra is not None else {}, report=report, force=force,
                warn=warn)
    return result
