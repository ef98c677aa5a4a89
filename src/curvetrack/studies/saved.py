"""Saved results of any kind: a run's directory or a sweep's, read back; their tables."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Union

from curvetrack.experiments.result import RunDirectoryError, RunResult
from curvetrack.studies.sweep import SweepResult
from curvetrack.views.tables import markdown_table, runs_markdown

__all__ = ["load", "markdown"]


def load(directory: str | Path) -> Union[RunResult, SweepResult]:
    """The run (:class:`~curvetrack.experiments.result.RunResult`) or the sweep
    (:class:`~curvetrack.studies.sweep.SweepResult`) saved in ``directory``, whichever it holds."""
    directory = Path(directory)
    if not directory.is_dir():
        raise RunDirectoryError(f"{directory}: not a directory")
    if (directory / "metrics.json").exists():
        return RunResult.load(directory)
    return SweepResult.load(directory)


def markdown(results: Iterable[tuple[Path, Union[RunResult, SweepResult]]]) -> str:
    """Markdown tables of (directory, result) pairs: the runs in their kinds' run tables, each
    sweep's configurations."""
    results = list(results)
    runs = [result.table_row(Path(directory).name) for directory, result in results if isinstance(result, RunResult)]
    parts = [runs_markdown(runs)] if runs else []
    for directory, result in results:
        if isinstance(result, SweepResult):
            parts.append(f"**{result.name}**\n\n" + markdown_table(*result.table()))
    return "\n\n".join(parts)
