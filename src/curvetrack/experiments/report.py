"""Tabulate finished runs: ``python -m curvetrack.experiments.report RUN_DIR ...`` prints Markdown."""

from __future__ import annotations

import json
import sys
from pathlib import Path

__all__ = ["markdown_table"]

COLUMNS = (
    ("run", lambda n, s, m: n),
    ("robots", lambda n, s, m: m["robots"]),
    ("dynamics", lambda n, s, m: s["robots"]["dynamics"]),
    ("mode", lambda n, s, m: m["mode"]),
    ("avoidance", lambda n, s, m: s["mpc"]["avoidance"]),
    ("noise dB", lambda n, s, m: "-" if s["noise"]["power_db"] is None else f"{s['noise']['power_db']:g}"),
    ("collisions", lambda n, s, m: m["collisions"]),
    ("min dist [m]", lambda n, s, m: f"{m['min_pair_distance']:.3f}"),
    ("W(t_f)", lambda n, s, m: f"{m['W_final']:.3g}"),
    ("solves", lambda n, s, m: m["solves"]),
    ("failures", lambda n, s, m: m["solver_failures"]),
    ("median solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['median']:.2f}"),
    ("mean solve w/o 1st cycle [ms]", lambda n, s, m: f"{m['solve_time_ms_after_first_cycle']['mean']:.2f}"),
    ("max solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['max']:.1f}"),
    ("loop wall [s]", lambda n, s, m: f"{m['wall_time_s']:.1f}"),
)


def markdown_table(directories: list[Path]) -> str:
    lines = ["| " + " | ".join(name for name, _ in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for directory in directories:
        metrics = json.loads((directory / "metrics.json").read_text(encoding="utf-8"))
        scenario = json.loads((directory / "scenario.json").read_text(encoding="utf-8"))
        lines.append("| " + " | ".join(str(get(directory.name, scenario, metrics)) for _, get in COLUMNS) + " |")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    print(markdown_table([Path(p) for p in sys.argv[1:] if (Path(p) / "metrics.json").exists()]))
