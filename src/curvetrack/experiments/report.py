"""Tabulate finished runs and sweeps as Markdown (the columns are each kind's).

    python -m curvetrack.experiments.report RUN_DIR ...
    python -m curvetrack.experiments.report --sweep SWEEP_OUT_DIR
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from curvetrack.experiments.kind import experiment_for

__all__ = ["markdown_table", "quad_markdown_table", "kind_table", "sweep_markdown"]


def _read(directory: Path) -> tuple[dict, dict]:
    metrics = json.loads((directory / "metrics.json").read_text(encoding="utf-8"))
    scenario = json.loads((directory / "scenario.json").read_text(encoding="utf-8"))
    return scenario, metrics


def kind_table(directories: list[Path], kind: str) -> str:
    """One row per run directory, in the columns of ``kind``'s experiment."""
    columns = experiment_for(kind).report_columns
    lines = ["| " + " | ".join(name for name, _ in columns) + " |", "|" + "---|" * len(columns)]
    for directory in directories:
        scenario, metrics = _read(directory)
        lines.append("| " + " | ".join(str(get(directory.name, scenario, metrics)) for _, get in columns) + " |")
    return "\n".join(lines)


def markdown_table(directories: list[Path]) -> str:
    """DMPC runs (Sec. 5.2) as one Markdown table."""
    return kind_table(directories, "dmpc")


def quad_markdown_table(directories: list[Path]) -> str:
    """Cascade and tracking runs (Sec. 5.1) as one Markdown table (their columns are the same)."""
    return kind_table(directories, "cascade")


def sweep_markdown(directory: Path) -> str:
    """The configuration table of a sweep (its collisions.csv) as Markdown, in its kind's columns."""
    directory = Path(directory)
    with open(directory / "collisions.csv", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    meta = directory / "sweep.json"
    kind = json.loads(meta.read_text(encoding="utf-8"))["kind"] if meta.exists() else "dmpc"
    columns = experiment_for(kind).sweep_report
    lines = ["| " + " | ".join(name for name, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(str(get(row)) for _, get in columns) + " |" for row in rows]
    return "\n".join(lines)


def main(argv: list[str]) -> None:  # pragma: no cover
    if argv[:1] == ["--sweep"]:
        print(sweep_markdown(Path(argv[1])))
        return
    runs = [Path(p) for p in argv if (Path(p) / "metrics.json").exists()]
    tables: dict[int, tuple[str, list[Path]]] = {}  # kinds that share their columns share a table
    for run in runs:
        kind = _read(run)[1].get("kind", "dmpc")
        tables.setdefault(id(experiment_for(kind).report_columns), (kind, []))[1].append(run)
    print("\n\n".join(kind_table(paths, kind) for kind, paths in tables.values()))


if __name__ == "__main__":  # pragma: no cover
    main(sys.argv[1:])
