"""Tables of runs and sweeps, as Markdown (``curvetrack report --markdown``, the docs' results
pages) or as plain text for the terminal: the headers and cells come from each kind's columns
(the results' ``table_row`` and ``table``); this module only lays them out."""

from __future__ import annotations

from typing import Sequence

__all__ = ["markdown_table", "text_table", "runs_markdown"]


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown table (pipes in cells escaped)."""
    cell = lambda value: str(value).replace("|", "\\|")  # noqa: E731
    lines = ["| " + " | ".join(cell(h) for h in headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A plain-text table, columns as wide as their widest cell; the first left-aligned, the
    others right-aligned."""
    cells = [[str(v) for v in row] for row in rows]
    widths = [max([len(h)] + [len(row[k]) for row in cells]) for k, h in enumerate(headers)]

    def line(values: Sequence[str]) -> str:
        return "  ".join(v.ljust(w) if k == 0 else v.rjust(w) for k, (v, w) in enumerate(zip(values, widths)))

    head = line(list(headers))
    return "\n".join([head, "-" * len(head), *(line(row) for row in cells)])


def runs_markdown(rows: Sequence[dict[str, str]]) -> str:
    """Runs as Markdown tables: one per set of columns (kinds that share their columns share a
    table), each row a run's ``table_row``."""
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row), []).append(row)
    return "\n\n".join(markdown_table(headers, [list(r.values()) for r in group]) for headers, group in groups.items())
