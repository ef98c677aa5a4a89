"""Monte Carlo sweeps (Figs. 5.12/5.14, and of any scenario kind) on dask.distributed, resumable.

A sweep file names a base scenario (any kind: ``dmpc``, ``cascade``, ``tracking``), a grid of
dotted keys to cross, and one or more series (each with its own overrides and trial count)::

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

Trial k of every configuration uses the same seed, hence the same initial positions (and the
same start perturbations, ``robots.start_perturbation`` / ``vehicle.start_perturbation``): the
configurations are compared on paired trials. What a trial keeps and how a configuration is
tabulated is its kind's (:class:`~curvetrack.experiments.kind.Experiment`). Each finished trial
is written as it completes (``trials/<configuration>/trial-<k>-<digest>.npz`` then ``.json``,
each atomically; the JSON marks it done), so an interrupted sweep resumes without redoing
finished trials and loses none. The digest is of every validated setting of the trial: a sweep
run again with another ``--set`` (or an edited sweep or scenario file) runs new trials and
reports only those; the old ones stay on disk.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from curvetrack.experiments.budget import BudgetError, check_budget
from curvetrack.experiments.kind import Experiment, Row, experiment_for
from curvetrack.params import Int, Name, Text
from curvetrack.scenario.load import (
    ScenarioError,
    apply_overrides,
    parse_override,
    read_toml,
    set_values,
    validate,
)
from curvetrack.storage import SaveError, Stage, write_csv_atomic, write_json_atomic, write_npz_atomic

__all__ = ["SweepSpec", "Trial", "SweepResult", "SweepDirectoryError", "load_sweep", "run_sweep", "run_trial", "run_trials", "stored_metrics",
           "check_scheduler"]


class _Series(BaseModel):
    model_config = ConfigDict(extra="forbid")
    label: str = Field(pattern=r"^[A-Za-z0-9_.\-]+$")
    trials: int = Field(gt=0, le=100000, strict=True)
    set: dict[str, Any] = {}


class _SweepFile(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Optional[Name] = None
    description: Optional[Text] = None
    base: Text
    seed: Int(ge=0) = 0
    grid: dict[str, list[Any]] = {}
    set: dict[str, Any] = {}
    series: list[_Series] = Field(min_length=1)


@dataclass(frozen=True)
class Trial:
    configuration: str  # directory-safe id
    labels: dict  # series and grid values
    index: int
    scenario: dict  # raw (validated) scenario table
    digest: str = ""  # of every validated setting: a changed setting is a new trial


@dataclass(frozen=True)
class SweepSpec:
    name: str
    grid_keys: tuple[str, ...]
    trials: tuple[Trial, ...]
    kind: str = "dmpc"

    @property
    def experiment(self) -> Experiment:
        return experiment_for(self.kind)


def _slug(labels: dict) -> str:
    parts = [f"{k.split('.')[-1]}={v}" for k, v in labels.items()]
    return re.sub(r"[^A-Za-z0-9_.=\-]+", "_", "_".join(parts))


def settings_digest(settings) -> str:
    """Of every validated setting of a trial (defaults included), so that a trial stored under
    other settings is never taken for this one."""
    text = json.dumps(settings.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def load_sweep(path: str | Path, overrides: list[str] = (), max_trials: int | None = None,
               max_memory: float | None = None, max_time: float | None = None) -> SweepSpec:
    """Read and validate a sweep file and every scenario it implies, each trial's memory and
    time estimate against the limits (:func:`~curvetrack.experiments.budget.check_budget`);
    raises ScenarioError (or BudgetError)."""
    path = Path(path)
    raw = read_toml(path)
    try:
        spec = _SweepFile.model_validate(raw)
    except ValidationError as error:
        first = error.errors()[0]
        key = ".".join(str(p) for p in first["loc"])
        raise ScenarioError(f"{path.name}: {key}: {first['msg'].lower()}") from None
    base = read_toml((path.parent / spec.base).resolve())
    grid_keys = tuple(spec.grid)
    for item in overrides:
        key, _ = parse_override(item)
        if key in grid_keys:
            raise ScenarioError(f"--set {key}: is a key of this sweep's grid ({path.name}); change the grid instead")
    base = apply_overrides(set_values(base, spec.set), overrides)
    trials: list[Trial] = []
    kinds = set()
    for series in spec.series:
        count = min(series.trials, max_trials) if max_trials else series.trials
        for values in itertools.product(*(spec.grid[k] for k in grid_keys)):
            labels = {"series": series.label, **dict(zip(grid_keys, values))}
            table = set_values(set_values(base, series.set), dict(zip(grid_keys, values)))
            for k in range(count):
                scenario = set_values(table, {"seed": spec.seed + k})
                try:
                    settings = validate(scenario)
                    if k == 0:  # the trials of a configuration differ only in their seed
                        experiment = experiment_for(settings.kind)
                        check_budget(experiment.estimate(settings), max_memory, max_time)
                except (ScenarioError, BudgetError) as error:
                    raise ScenarioError(f"{path.name} [{_slug(labels)}]: {error}") from None
                kinds.add(settings.kind)
                trials.append(Trial(_slug(labels), labels, k, scenario, settings_digest(settings)))
    if len(kinds) > 1:
        raise ScenarioError(f"{path.name}: every trial must be of one kind (got {', '.join(sorted(kinds))})")
    return SweepSpec(name=spec.name or path.stem, grid_keys=grid_keys, trials=tuple(trials),
                     kind=kinds.pop() if kinds else "dmpc")


def run_trial(scenario: dict) -> tuple[dict, dict[str, np.ndarray]]:
    """Run one trial (in a worker process): its metrics and the arrays its kind keeps for the study."""
    import os

    # Trials already fill the cores, one per worker: the compiled kernels' OpenMP threads would
    # only contend with them (CURVETRACK_THREADS set by the user wins).
    os.environ.setdefault("CURVETRACK_THREADS", "1")
    from curvetrack.experiments.runner import run_scenario

    settings = validate(scenario)
    result = run_scenario(settings)
    return result.metrics.to_json(), experiment_for(settings.kind).trial_arrays(result)


def _trial_paths(out: Path, trial: Trial) -> tuple[Path, Path]:
    folder = out / "trials" / trial.configuration
    stem = f"trial-{trial.index:04d}-{trial.digest}" if trial.digest else f"trial-{trial.index:04d}"
    return folder / f"{stem}.json", folder / f"{stem}.npz"


def check_scheduler(address: str, timeout: float = 3.0) -> None:
    """Refuse (ScenarioError, one line) a ``--scheduler`` that is malformed or where nothing
    listens, within ``timeout`` seconds, before any work."""
    import socket
    from urllib.parse import urlsplit

    parts = urlsplit(address if "://" in address else f"tcp://{address}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ("tcp", "tls") or not parts.hostname or port is None:
        raise ScenarioError(f"--scheduler {address}: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:8786)")
    try:
        with socket.create_connection((parts.hostname, port), timeout=timeout):
            pass
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise ScenarioError(f"--scheduler {address}: no scheduler answers there ({reason})") from None


def _store(out: Path, trial: Trial, metrics: dict, arrays: dict) -> None:
    json_path, npz_path = _trial_paths(out, trial)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    write_npz_atomic(npz_path, **arrays)
    write_json_atomic(json_path, {"configuration": trial.configuration, "labels": trial.labels, "trial": trial.index,
                                  "seed": trial.scenario.get("seed"), "settings_digest": trial.digest,
                                  "metrics": metrics})


def run_sweep(
    spec: SweepSpec,
    out: Path,
    scheduler: str | None = None,
    workers: int = 2,
    progress: Callable[[int, int], None] | None = None,
    echo: Callable[[str], None] = print,
    failures: list[str] | None = None,
) -> str:
    """Run the trials not yet stored under ``out``; then write the tables and figures.

    Connects to the cluster first (``scheduler``: a running dask scheduler, else a local cluster
    of ``workers`` processes): an address that does not answer as a dask scheduler is refused
    (:class:`ScenarioError`) before ``out`` is created. Returns the configuration table as
    text; a trial that raised is described in ``failures`` (if given) and at the end of the text,
    and is not stored, so the next run retries it.
    """
    out = Path(out)
    pending = [trial for trial in spec.trials if not _trial_paths(out, trial)[0].exists()]
    failures = [] if failures is None else failures
    cluster = client = None
    if pending:
        cluster, client = connect(scheduler, workers)
    try:
        out.mkdir(parents=True, exist_ok=True)
        done = len(spec.trials) - len(pending)
        echo(f"sweep {spec.name}: {len(spec.trials)} trials, {done} already stored, {len(pending)} to run -> {out}/")
        if pending:
            run_trials(client, pending, out, progress, failures, done, len(spec.trials))
    finally:
        if client is not None:
            close(client, cluster)
    summary = summarize(spec, out)
    for line in failures:
        summary += f"\nFAILED (will be retried on the next run): {line}"
    return summary


def _start_cluster(workers: int):
    """A local cluster whose worker processes ignore SIGINT (they inherit the ignored signal):
    Ctrl-C reaches only this process, which stops the sweep in order, instead of every worker
    printing its own traceback."""
    import logging
    import signal

    from distributed import LocalCluster

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        # ":0": any free port for the scheduler's HTTP endpoint (8787 may be taken by another cluster).
        # silence_logs: the workers' own log (a cancelled trial on Ctrl-C, a heartbeat that meets the
        # closing scheduler) stays out of the terminal; a trial's failure comes back as its exception
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
                            silence_logs=logging.CRITICAL)
    finally:
        signal.signal(signal.SIGINT, previous)


SCHEDULER_TIMEOUT_S = 10.0


def connect(scheduler: str | None, workers: int):
    """(local cluster or None, client). A ``scheduler`` address where something listens but no
    dask scheduler answers (a web server, a silent port) is refused in one line within
    :data:`SCHEDULER_TIMEOUT_S`: dask's client may otherwise wait, or read the other side's bytes
    as a message length and try to allocate exabytes."""
    import threading

    from distributed import Client

    if scheduler is None:
        cluster = _start_cluster(workers)
        return cluster, Client(cluster, timeout=SCHEDULER_TIMEOUT_S)
    outcome: dict = {}

    def connect() -> None:
        try:
            outcome["client"] = Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except BaseException as error:  # noqa: BLE001 - MemoryError included: any failure is a refusal
            outcome["error"] = error

    thread = threading.Thread(target=connect, daemon=True)
    thread.start()
    thread.join(SCHEDULER_TIMEOUT_S + 2.0)
    if "client" in outcome:
        return None, outcome["client"]
    error = outcome.get("error")
    why = f"{type(error).__name__}" if error is not None else f"no answer in {SCHEDULER_TIMEOUT_S + 2.0:g} s"
    raise ScenarioError(f"--scheduler {scheduler}: something listens there, but not a dask scheduler ({why})")


def close(client, cluster) -> None:
    """Close the client and the local cluster; their complaints while they shut down (cancelled
    trials after a Ctrl-C, a worker's heartbeat meeting the closed scheduler) are expected and
    say nothing about the trials."""
    import logging

    quiet = [logging.getLogger(name) for name in ("distributed", "tornado", "asyncio")]
    levels = [logger.level for logger in quiet]
    for logger in quiet:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        client.close()
        if cluster is not None:
            cluster.close()
    finally:
        for logger, level in zip(quiet, levels):
            logger.setLevel(level)


def stored_metrics(out: Path, trial: Trial) -> Optional[dict]:
    """The metrics of ``trial`` if it is stored under ``out`` (finished earlier), else None."""
    json_path = _trial_paths(Path(out), trial)[0]
    if not json_path.exists():
        return None
    return json.loads(json_path.read_text(encoding="utf-8"))["metrics"]


def run_trials(client, pending, out: Path, progress=None, failures: Optional[list] = None, done: int = 0,
               total: Optional[int] = None) -> int:
    """Submit the ``pending`` trials to the dask ``client``, store each under ``out`` as it
    finishes (a trial that raised is described in ``failures`` and not stored); Ctrl-C
    (KeyboardInterrupt) propagates, every finished trial already stored. ``progress(done,
    total)`` after each. Returns ``done`` plus the trials that finished."""
    from distributed import as_completed

    futures = {client.submit(run_trial, trial.scenario, pure=False,
                             key=f"trial-{trial.configuration}-{trial.index}-{trial.digest}"): trial
               for trial in pending}
    total = len(pending) + done if total is None else total
    failures = [] if failures is None else failures
    if progress:
        progress(done, total)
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
            progress(done, total)
    return done


def _group_label(key: str, value) -> str:
    """A box group's tick label: "Δ = 0.3 s" for ``mpc.horizon``, "key = value" otherwise."""
    return f"Δ = {value} s" if key == "mpc.horizon" else f"{key.split('.')[-1]} = {value}"


def _collect(spec: SweepSpec, out: Path) -> tuple[dict, dict, dict]:
    """The stored trials of every configuration: (their results.csv rows, their typed rows of the
    kind, their kept arrays), by configuration."""
    experiment = spec.experiment
    rows, typed, arrays = {}, {}, {}
    for trial in spec.trials:
        json_path, npz_path = _trial_paths(out, trial)
        if not json_path.exists():
            continue
        record = json.loads(json_path.read_text(encoding="utf-8"))
        row = experiment.trial_row.of(experiment.metrics.from_json(record["metrics"]))
        labels = {k.split(".")[-1] if k != "series" else k: v for k, v in trial.labels.items()}
        rows.setdefault(trial.configuration, []).append({
            "configuration": trial.configuration, **labels, "trial": trial.index, "seed": record.get("seed"),
            **row.model_dump()})
        typed.setdefault(trial.configuration, []).append(row)
        with np.load(npz_path) as data:
            arrays.setdefault(trial.configuration, []).append({k: data[k] for k in data.files})
    return rows, typed, arrays


def summarize(spec: SweepSpec, out: Path) -> str:
    """results.csv (a row per trial), collisions.csv (a row per configuration), sweep.json, the box
    plots; returns the configuration table as text. The columns are the kind's.

    Written together (:class:`~curvetrack.storage.Stage`: beside ``out`` first, then renamed into
    it, the trials left where they are), so that a summary that cannot be completed (a full disk)
    leaves the previous one as it was (:class:`~curvetrack.storage.SaveError`, one line; the
    trials are stored already)."""
    out = Path(out)
    stage = Stage(out, ("results.csv", "collisions.csv", "sweep.json"))
    try:
        stage.open()
        table = _summary_files(spec, out, stage.path)
        stage.commit()
    except OSError as error:
        raise SaveError(f"cannot write the sweep's summary in {out} ({error.strerror or error}): its tables and "
                        f"figures are as they were; every finished trial is stored in {out}/trials (run the sweep "
                        "again to write them)", target=out) from None
    finally:
        stage.close()
    return table + f"\nwrote {out}/results.csv, collisions.csv, box_*.png"


def _summary_files(spec: SweepSpec, out: Path, stage: Path) -> str:
    """:func:`summarize`'s files, from the trials stored in ``out``, into ``stage``."""
    from curvetrack.views.tables import text_table

    experiment = spec.experiment
    rows, typed, arrays = _collect(spec, out)
    every = [row for mine in rows.values() for row in mine]
    if every:
        write_csv_atomic(stage / "results.csv", every)
    configurations = list(dict.fromkeys(trial.configuration for trial in spec.trials))
    expected = {c: sum(1 for t in spec.trials if t.configuration == c) for c in configurations}
    table = [experiment.configuration_row(configuration=c, trials_done=len(typed.get(c, [])), trials=expected[c],
                                          **experiment.summarise(typed.get(c, []), arrays.get(c, [])))
             for c in configurations]
    write_csv_atomic(stage / "collisions.csv", [row.model_dump() for row in table])
    write_json_atomic(stage / "sweep.json", {"name": spec.name, "kind": spec.kind, "grid": list(spec.grid_keys),
                                             "configurations": configurations})
    _draw_boxes(spec, stage, {row.configuration: row for row in table}, typed, arrays)
    headers = [column.header for column in experiment.configuration_columns]
    cells = [[str(column.value(row)) for column in experiment.configuration_columns] for row in table]
    return text_table(headers, cells)


def _draw_boxes(spec: SweepSpec, out: Path, summaries: dict, typed: dict, arrays: dict) -> None:
    """Box plots, one figure per series and measure (the dissertation's a/b and c/d panels). With a
    grid of two keys, in its layout: grouped by the second key (Delta), coloured by the first (the
    scheme), each box noted with its trials with a collision."""
    from curvetrack.views.plots import boxplot_grouped, boxplot_groups

    labels = {t.configuration: t.labels for t in spec.trials}
    configurations = list(summaries)
    for series in dict.fromkeys(t.labels["series"] for t in spec.trials):
        mine = [c for c in configurations if c in typed and c.startswith(f"series={series}")]
        for box in spec.experiment.sweep_boxes if mine else ():
            groups = [(c, np.asarray(box.collect(typed[c], arrays[c]), dtype=float)) for c in mine]
            groups = [(c, values[np.isfinite(values)]) for c, values in groups]
            if not any(len(values) for _, values in groups):
                continue
            path, title = out / f"box_{box.name}_{series}.png", f"{spec.name} ({', '.join(filter(None, (series, box.note)))})"
            if len(spec.grid_keys) != 2:
                boxplot_groups([(c.replace(f"series={series}_", "").replace("_", "\n"), values)
                                for c, values in groups if len(values)], box.label, path, log=box.log, title=title)
                continue
            first, second = spec.grid_keys
            noted = [(_group_label(second, labels[c][second]), str(labels[c][first]), values,
                      f"{summaries[c].trials_with_collision}/{summaries[c].trials_done} collided") for c, values in groups]
            boxplot_grouped(noted, box.label, path, log=box.log, title=title,
                            group_title="prediction horizon" if second == "mpc.horizon" else second,
                            colour_title=first.split(".")[-1])


class _SweepMeta(BaseModel):
    """sweep.json read back (a sweep directory is untrusted input): its name, kind and grid keys."""

    model_config = ConfigDict(extra="ignore")
    name: Optional[Name] = None
    kind: Optional[Name] = None
    grid: list[Name] = []


@dataclass(frozen=True)
class SweepResult:
    """A finished (or partly finished) sweep read back from its directory: ``name``, ``kind``,
    ``grid`` (its keys), ``trials`` (results.csv: a dict per trial) and ``configurations``
    (collisions.csv: the kind's typed rows)."""

    name: str
    kind: str
    grid: tuple[str, ...]
    trials: tuple[dict, ...]
    configurations: tuple[Row, ...]
    directory: Path

    @classmethod
    def load(cls, directory: str | Path) -> "SweepResult":
        """:class:`SweepDirectoryError` (one line) for a directory that is not a sweep's."""
        directory = Path(directory)
        needed = [directory / name for name in ("collisions.csv", "results.csv")]
        if not all(p.is_file() for p in needed):
            raise SweepDirectoryError(f"{directory}: neither a run (metrics.json) nor a sweep (collisions.csv, "
                                      "results.csv)")
        try:
            meta = json.loads((directory / "sweep.json").read_text(encoding="utf-8")) \
                if (directory / "sweep.json").exists() else {}
            meta = _SweepMeta.model_validate_json(json.dumps(meta), strict=True).model_dump(exclude_none=True) \
                if isinstance(meta, dict) else _SweepMeta.model_validate(meta)
            experiment = experiment_for(meta.get("kind", "dmpc"))
            trials = tuple(_read_csv(directory / "results.csv"))
            rows = tuple(experiment.configuration_row.from_csv(row) for row in _read_csv(directory / "collisions.csv"))
        except (OSError, ValueError, KeyError, csv.Error, ValidationError) as error:
            raise SweepDirectoryError(f"{directory}: damaged sweep ({type(error).__name__})") from None
        return cls(name=str(meta.get("name", directory.name)), kind=experiment.kind, grid=tuple(meta.get("grid", ())),
                   trials=trials, configurations=rows, directory=directory)

    def table(self) -> tuple[list[str], list[list[str]]]:
        """The configuration table of the kind: (headers, rows of cells)."""
        columns = experiment_for(self.kind).configuration_columns
        return [c.header for c in columns], [[str(c.value(row)) for c in columns] for row in self.configurations]

    def to_pandas(self, table: str = "trials"):
        """A :class:`pandas.DataFrame` of the trials (results.csv: a row per trial, numbers as
        numbers) or, ``table="configurations"``, of collisions.csv."""
        import pandas as pd

        if table == "configurations":
            return pd.DataFrame([row.model_dump() for row in self.configurations])
        if table != "trials":
            raise ValueError(f"table: {table!r} is not 'trials' or 'configurations'")
        return pd.read_csv(self.directory / "results.csv")

    def report(self, out: str | Path) -> Path:
        """Write the sweep's self-contained HTML page (:mod:`curvetrack.views.html`) to ``out``."""
        from curvetrack.views.html import sweep_page

        return sweep_page(self, Path(out))


class SweepDirectoryError(ValueError):
    """A directory that is not a readable sweep; ``str(error)`` is one line saying why."""


def _read_csv(path: Path) -> list[dict]:
    with open(path, encoding="utf-8", newline="") as handle:
        return list(csv.DictReader(handle))
