"""Monte Carlo sweeps (Figs. 5.12/5.14) on dask.distributed, resumable.

A sweep file names a base scenario, a grid of dotted keys to cross, and one or more series
(each with its own overrides and trial count)::

    name = "fig5-12"
    base = "../scenarios/dmpc-distributed-small.toml"   # relative to the sweep file
    seed = 100                                           # trial k uses seed + k in every configuration
    [grid]
    "mpc.horizon" = [0.3, 0.5, 1.0]
    "mpc.avoidance" = ["exponential", "set"]
    [[series]]
    label = "single"
    trials = 30
    set = { "robots.dynamics" = "single" }

Trial k of every configuration uses the same seed, hence the same initial positions: the
configurations are compared on paired trials. Each finished trial is written as it completes
(``trials/<configuration>/trial-<k>.npz`` then ``.json``, each atomically; the JSON marks it
done), so an interrupted sweep resumes without redoing finished trials and loses none.
"""

from __future__ import annotations

import csv
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from curvetrack.experiments.result import write_json_atomic, write_npz_atomic
from curvetrack.scenario.load import ScenarioError, apply_overrides, read_toml, validate

__all__ = ["SweepSpec", "Trial", "load_sweep", "run_sweep", "run_trial"]


class _Series(BaseModel):
    model_config = ConfigDict(extra="forbid")
    label: str = Field(pattern=r"^[A-Za-z0-9_.\-]+$")
    trials: int = Field(gt=0, le=100000, strict=True)
    set: dict[str, Any] = {}


class _SweepFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Optional[str] = None
    description: Optional[str] = None
    base: str
    seed: int = Field(default=0, ge=0, strict=True)
    grid: dict[str, list[Any]] = {}
    set: dict[str, Any] = {}
    series: list[_Series] = Field(min_length=1)


@dataclass(frozen=True)
class Trial:
    configuration: str  # directory-safe id
    labels: dict  # series and grid values
    index: int
    scenario: dict  # raw (validated) scenario table


@dataclass(frozen=True)
class SweepSpec:
    name: str
    grid_keys: tuple[str, ...]
    trials: tuple[Trial, ...]


def _toml_literal(value: Any) -> str:
    return json.dumps(value)  # JSON scalars and arrays are valid TOML values


def _slug(labels: dict) -> str:
    parts = [f"{k.split('.')[-1]}={v}" for k, v in labels.items()]
    return re.sub(r"[^A-Za-z0-9_.=\-]+", "_", "_".join(parts))


def load_sweep(path: str | Path, overrides: list[str] = (), max_trials: int | None = None) -> SweepSpec:
    """Read and validate a sweep file and every scenario it implies; raises ScenarioError."""
    path = Path(path)
    raw = read_toml(path)
    try:
        spec = _SweepFile.model_validate(raw)
    except ValidationError as error:
        first = error.errors()[0]
        key = ".".join(str(p) for p in first["loc"])
        raise ScenarioError(f"{path.name}: {key}: {first['msg'].lower()}") from None
    base = read_toml((path.parent / spec.base).resolve())
    base = apply_overrides(base, [f"{k}={_toml_literal(v)}" for k, v in spec.set.items()])
    base = apply_overrides(base, overrides)
    grid_keys = tuple(spec.grid)
    trials: list[Trial] = []
    for series in spec.series:
        count = min(series.trials, max_trials) if max_trials else series.trials
        for values in itertools.product(*(spec.grid[k] for k in grid_keys)):
            labels = {"series": series.label, **dict(zip(grid_keys, values))}
            items = [f"{k}={_toml_literal(v)}" for k, v in series.set.items()]
            items += [f"{k}={_toml_literal(v)}" for k, v in zip(grid_keys, values)]
            table = apply_overrides(base, items)
            for k in range(count):
                scenario = apply_overrides(table, [f"seed={spec.seed + k}"])
                try:
                    validate(scenario)
                except ScenarioError as error:
                    raise ScenarioError(f"{path.name} [{_slug(labels)}]: {error}") from None
                trials.append(Trial(_slug(labels), labels, k, scenario))
    return SweepSpec(name=spec.name or path.stem, grid_keys=grid_keys, trials=tuple(trials))


def run_trial(scenario: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """Run one trial (in a worker process): its metrics and the arrays kept for the study."""
    import os

    # Trials already fill the cores, one per worker: the fast solver's OpenMP threads would
    # only contend with them (CURVETRACK_THREADS set by the user wins).
    os.environ.setdefault("CURVETRACK_THREADS", "1")
    from curvetrack.experiments.dmpc import run_dmpc

    result = run_dmpc(validate(scenario))
    arrays = {
        "solve_time_s": result.solves["time_s"],
        "solve_success": result.solves["success"],
        "t": result.t,
        "W": result.W,
    }
    return result.metrics, arrays


def _trial_paths(out: Path, trial: Trial) -> tuple[Path, Path]:
    folder = out / "trials" / trial.configuration
    return folder / f"trial-{trial.index:04d}.json", folder / f"trial-{trial.index:04d}.npz"


def _store(out: Path, trial: Trial, metrics: dict, arrays: dict) -> None:
    json_path, npz_path = _trial_paths(out, trial)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    write_npz_atomic(npz_path, **arrays)
    write_json_atomic(json_path, {"configuration": trial.configuration, "labels": trial.labels, "trial": trial.index,
                                  "seed": trial.scenario.get("seed"), "metrics": metrics})


def run_sweep(
    spec: SweepSpec,
    out: Path,
    scheduler: str | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    echo: Callable[[str], None] = print,
    failures: list[str] | None = None,
) -> str:
    """Run the trials not yet stored under ``out``; then write the table and figures.

    Returns the collisions table as text; a trial that raised is described in ``failures`` (if
    given) and at the end of the text, and is not stored, so the next run retries it.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pending = [trial for trial in spec.trials if not _trial_paths(out, trial)[0].exists()]
    done = len(spec.trials) - len(pending)
    echo(f"sweep {spec.name}: {len(spec.trials)} trials, {done} already stored, {len(pending)} to run -> {out}/")
    failures = [] if failures is None else failures
    if pending:
        from distributed import Client, LocalCluster, as_completed

        cluster = None
        if scheduler is None:
            # ":0": any free port for the scheduler's HTTP endpoint (8787 may be taken by another cluster).
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0")
        client = Client(scheduler if scheduler is not None else cluster)
        try:
            futures = {client.submit(run_trial, trial.scenario, pure=False, key=f"trial-{trial.configuration}-{trial.index}"): trial
                       for trial in pending}
            if progress:
                progress(done, len(spec.trials))
            for future in as_completed(futures):
                trial = futures[future]
                try:
                    metrics, arrays = future.result()
                except Exception as error:  # noqa: BLE001 - one trial's failure must not stop the sweep
                    failures.append(f"{trial.configuration} trial {trial.index}: {type(error).__name__}: {error}")
                else:
                    _store(out, trial, metrics, arrays)
                done += 1
                if progress:
                    progress(done, len(spec.trials))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    summary = summarize(spec, out)
    for line in failures:
        summary += f"\nFAILED (will be retried on the next run): {line}"
    return summary


def summarize(spec: SweepSpec, out: Path) -> str:
    """results.csv, collisions.csv, the box plots; returns the collisions table as text."""
    from curvetrack.plots import boxplot_groups

    rows, times, finals = [], {}, {}
    for trial in spec.trials:
        json_path, npz_path = _trial_paths(out, trial)
        if not json_path.exists():
            continue
        record = json.loads(json_path.read_text(encoding="utf-8"))
        m = record["metrics"]
        rows.append({
            "configuration": trial.configuration, **{k.split(".")[-1] if k != "series" else k: v for k, v in trial.labels.items()},
            "trial": trial.index, "seed": record.get("seed"), "collisions": m["collisions"],
            "min_pair_distance": m["min_pair_distance"], "W_final": m["W_final"], "solves": m["solves"],
            "solver_failures": m["solver_failures"], "solve_time_median_ms": m["solve_time_ms"]["median"],
            "solve_time_p95_ms": m["solve_time_ms"]["p95"], "wall_time_s": m["wall_time_s"],
        })
        with np.load(npz_path) as data:
            times.setdefault(trial.configuration, []).append(data["solve_time_s"] * 1e3)
        finals.setdefault(trial.configuration, []).append(m["W_final"])
    if rows:
        with open(out / "results.csv", "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    # Collisions per configuration.
    table = []
    configurations = list(dict.fromkeys(trial.configuration for trial in spec.trials))
    expected = {c: sum(1 for t in spec.trials if t.configuration == c) for c in configurations}
    for c in configurations:
        mine = [r for r in rows if r["configuration"] == c]
        table.append({
            "configuration": c, "trials_done": len(mine), "trials": expected[c],
            "trials_with_collision": sum(1 for r in mine if r["collisions"] > 0),
            "colliding_pairs": sum(r["collisions"] for r in mine),
            "W_final_median": float(np.median([r["W_final"] for r in mine])) if mine else None,
            "solve_time_median_ms": float(np.median(np.concatenate(times[c]))) if mine else None,
            "solver_failures": sum(r["solver_failures"] for r in mine),
        })
    with open(out / "collisions.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    # Box plots, one pair of figures per series (the dissertation's a/b and c/d panels).
    for series in dict.fromkeys(t.labels["series"] for t in spec.trials):
        mine = [c for c in configurations if c in finals and c.startswith(f"series={series}")]
        if not mine:
            continue
        label = lambda c: c.replace(f"series={series}_", "").replace("_", "\n")  # noqa: E731
        boxplot_groups([(label(c), finals[c]) for c in mine], "W(t_f)", out / f"box_W_final_{series}.png",
                       log=True, title=f"{spec.name}: W at t_f ({series})")
        boxplot_groups([(label(c), np.concatenate(times[c])) for c in mine], "local solve time [ms]",
                       out / f"box_solve_time_{series}.png", log=True, title=f"{spec.name}: local solve time ({series})")
    header = f"{'configuration':<48} {'done':>9} {'collided':>9} {'W_final med':>12} {'solve ms med':>13} {'failures':>9}"
    lines = [header, "-" * len(header)]
    for r in table:
        w = f"{r['W_final_median']:.4g}" if r["W_final_median"] is not None else "-"
        s = f"{r['solve_time_median_ms']:.3f}" if r["solve_time_median_ms"] is not None else "-"
        lines.append(f"{r['configuration']:<48} {r['trials_done']:>4}/{r['trials']:<4} {r['trials_with_collision']:>9} "
                     f"{w:>12} {s:>13} {r['solver_failures']:>9}")
    lines.append(f"wrote {out}/results.csv, collisions.csv, box_*.png")
    return "\n".join(lines)
