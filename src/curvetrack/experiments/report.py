"""Tabulate finished runs and sweeps as Markdown.

    python -m curvetrack.experiments.report RUN_DIR ...
    python -m curvetrack.experiments.report --sweep SWEEP_OUT_DIR
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

__all__ = ["markdown_table", "quad_markdown_table", "sweep_markdown"]

COLUMNS = (
    ("run", lambda n, s, m: n),
    ("robots", lambda n, s, m: m["robots"]),
    ("dynamics", lambda n, s, m: s["robots"]["dynamics"]),
    ("mode", lambda n, s, m: m["mode"]),
    ("avoidance", lambda n, s, m: s["mpc"]["avoidance"]),
    ("noise dB", lambda n, s, m: "-" if s["noise"]["power_db"] is None else f"{s['noise']['power_db']:g}"),
    ("collisions", lambda n, s, m: m["collisions"]),
    ("min dist [m]", lambda n, s, m: "-" if m["min_pair_distance"] is None else f"{m['min_pair_distance']:.3f}"),
    ("W(t_f)", lambda n, s, m: f"{m['W_final']:.3g}"),
    ("solves", lambda n, s, m: m["solves"]),
    ("failures", lambda n, s, m: m["solver_failures"]),
    ("median solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['median']:.2f}"),
    ("mean solve w/o 1st cycle [ms]", lambda n, s, m: f"{m['solve_time_ms_after_first_cycle']['mean']:.2f}"),
    ("max solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['max']:.1f}"),
    ("loop wall [s]", lambda n, s, m: f"{m['wall_time_s']:.1f}"),
)


def _table(directories: list[Path], columns) -> str:
    """One row per run directory; each column reads (name, scenario.json, metrics.json)."""
    lines = ["| " + " | ".join(name for name, _ in columns) + " |", "|" + "---|" * len(columns)]
    for directory in directories:
        metrics = json.loads((directory / "metrics.json").read_text(encoding="utf-8"))
        scenario = json.loads((directory / "scenario.json").read_text(encoding="utf-8"))
        lines.append("| " + " | ".join(str(get(directory.name, scenario, metrics)) for _, get in columns) + " |")
    return "\n".join(lines)


def markdown_table(directories: list[Path]) -> str:
    """DMPC runs (Sec. 5.2) as one Markdown table."""
    return _table(directories, COLUMNS)


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


QUAD_COLUMNS = (
    ("run", lambda n, s, m: n),
    ("kind", lambda n, s, m: m["kind"]),
    ("robots", lambda n, s, m: m["robots"]),
    ("controller", lambda n, s, m: "robust" if m["robust"] else "nominal"),
    ("acceleration", lambda n, s, m: m["acceleration"]),
    ("collisions", lambda n, s, m: m["collisions"]),
    ("min dist [m]", lambda n, s, m: _fmt(m["min_pair_distance"], ".3f")),
    ("W(t_f)", lambda n, s, m: _fmt(m.get("W_final"), ".3g")),
    ("RMS error [m]", lambda n, s, m: _fmt(m.get("rms_position_error_m"), ".4f")),
    ("RMS error after transient [m]", lambda n, s, m: _fmt(m.get("rms_position_error_steady_m"), ".4f")),
    ("rotor-saturated steps", lambda n, s, m: sum(m["rotor_saturated_steps"])),
    ("loop wall [s]", lambda n, s, m: f"{m['wall_time_s']:.1f}"),
)


def quad_markdown_table(directories: list[Path]) -> str:
    """Cascade and tracking runs (Sec. 5.1) as one Markdown table."""
    return _table(directories, QUAD_COLUMNS)


def _kind(directory: Path) -> str:
    return json.loads((directory / "metrics.json").read_text(encoding="utf-8")).get("kind", "dmpc")


def sweep_markdown(directory: Path) -> str:
    """The collisions table of a sweep (its collisions.csv) as Markdown."""
    with open(Path(directory) / "collisions.csv", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    lines = ["| configuration | trials with a collision | colliding pairs | median W(t_f) | median local solve [ms] | solver failures |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        name = r["configuration"].replace("series=", "").replace("_avoidance=", " ").replace("_horizon=", " Δ=")
        w = f"{float(r['W_final_median']):.3g}" if r["W_final_median"] else "-"
        t = f"{float(r['solve_time_median_ms']):.2f}" if r["solve_time_median_ms"] else "-"
        lines.append(f"| {name} | {r['trials_with_collision']}/{r['trials_done']} | {r['colliding_pairs']} | {w} | {t} | "
                     f"{r['solver_failures']} |")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover
    if sys.argv[1:2] == ["--sweep"]:
        print(sweep_markdown(Path(sys.argv[2])))
    else:
        runs = [Path(p) for p in sys.argv[1:] if (Path(p) / "metrics.json").exists()]
        dmpc = [r for r in runs if _kind(r) == "dmpc"]
        quad = [r for r in runs if _kind(r) != "dmpc"]
        print("\n\n".join(table for table in ((markdown_table(dmpc) if dmpc else ""),
                                                (quad_markdown_table(quad) if quad else "")) if table))
