"""One entry point for every scenario kind: validated settings -> :class:`RunResult`."""

from __future__ import annotations

from typing import Callable, Optional

from pydantic import ValidationError

from curvetrack.experiments.budget import check_budget
from curvetrack.experiments.kind import experiment_for
from curvetrack.experiments.result import RunResult
from curvetrack.scenario.common import ScenarioError

__all__ = ["prepare_scenario", "run_scenario", "result_of"]


def prepare_scenario(settings, max_memory: Optional[float] = None, max_time: Optional[float] = None,
                     warn: Callable[[str], None] = lambda _: None):
    """Everything that can refuse a run, before it starts: the kind's preflight (e.g. the fast
    solver without a compiler), the memory and time estimate against the limits
    (:func:`~curvetrack.experiments.budget.check_budget`), and the build (which checks the
    curve at the resolved starts). Returns the built configuration for :func:`run_scenario`;
    ``warn`` gets the preflight's warnings (a fallback to a slower solver)."""
    experiment = experiment_for(getattr(settings, "kind", None))
    for warning in experiment.preflight(settings) or ():
        warn(warning)
    check_budget(experiment.estimate(settings), max_memory, max_time)
    try:
        return experiment.build(settings)
    except ValidationError as error:  # a block's own rule on a value derived from the settings
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"]) or error.title
        raise ScenarioError(f"scenario: the derived setting {error.title}.{where}: {first['msg'].lower()}") from None


def run_scenario(settings, progress: Optional[Callable[[int, int], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None, config=None, simulate=None) -> RunResult:
    """Run a scenario of any registered kind (``dmpc``, ``cascade``, ``tracking``): check and
    build it (:func:`prepare_scenario`, with the default limits) unless ``config`` is its built
    configuration, simulate (with the kind's simulator, or ``simulate(settings, config, progress,
    should_stop)``, e.g. a swarm's world), measure."""
    experiment = experiment_for(getattr(settings, "kind", None))
    if config is None:
        config = prepare_scenario(settings)
    trace = (simulate or experiment.simulate)(settings, config, progress=progress, should_stop=should_stop)
    return result_of(settings, config, trace)


def result_of(settings, config, trace) -> RunResult:
    """The :class:`RunResult` of a trace of ``settings`` (built as ``config``), however it was run
    (in this process, or by a swarm's world)."""
    experiment = experiment_for(getattr(settings, "kind", None))
    scenario = settings.model_dump(mode="json")
    scenario["resolved"] = experiment.resolved(settings, config)
    return RunResult(scenario=scenario, metrics=experiment.measure(settings, trace), arrays=experiment.arrays(trace),
                     solves=experiment.solves(trace))
