"""One entry point for every scenario kind: validated settings -> :class:`RunResult`."""

from __future__ import annotations

from typing import Callable, Optional

from curvetrack.experiments.result import RunResult

__all__ = ["run_scenario"]


def run_scenario(settings, progress: Optional[Callable[[int, int], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> RunResult:
    """Run a scenario of any kind (``dmpc``, ``cascade``, ``tracking``)."""
    kind = getattr(settings, "kind", None)
    if kind == "dmpc":
        from curvetrack.experiments.dmpc import run_dmpc

        return run_dmpc(settings, progress=progress, should_stop=should_stop)
    if kind == "cascade":
        from curvetrack.experiments.cascade import run_cascade

        return run_cascade(settings, progress=progress, should_stop=should_stop)
    if kind == "tracking":
        from curvetrack.experiments.cascade import run_tracking

        return run_tracking(settings, progress=progress, should_stop=should_stop)
    raise ValueError(f"unknown scenario kind {kind!r}")
