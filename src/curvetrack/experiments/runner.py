"""One entry point for every scenario kind: validated settings -> :class:`RunResult`."""

from __future__ import annotations

from typing import Callable, Optional

from curvetrack.experiments.kind import experiment_for
from curvetrack.experiments.result import RunResult

__all__ = ["run_scenario"]


def run_scenario(settings, progress: Optional[Callable[[int, int], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> RunResult:
    """Run a scenario of any registered kind (``dmpc``, ``cascade``, ``tracking``): build its
    blocks, simulate, measure."""
    experiment = experiment_for(getattr(settings, "kind", None))
    config = experiment.build(settings)
    trace = experiment.simulate(settings, config, progress=progress, should_stop=should_stop)
    scenario = settings.model_dump(mode="json")
    scenario["resolved"] = experiment.resolved(settings, config)
    return RunResult(scenario=scenario, metrics=experiment.measure(settings, trace), arrays=experiment.arrays(trace),
                     solves=experiment.solves(trace))
