"""``curvetrack tune``: the MPC's weights and settings chosen by Optuna (docs/how-to/tune.md).

A study belongs to one scenario (the base) and searches a space of its settings
(:class:`Parameter`, ``--param KEY=LOW:HIGH[:log]`` or ``KEY=A|B|C``) for several objectives at
once (:data:`OBJECTIVES`): the time to W < 1, W(t_f) and how often every robot ends on the curve,
by default), with collisions as a constraint (a setting under which any run collides, with
another robot or an obstacle, is infeasible). Each Optuna trial is scored on the same ``seeds`` (the base seed + 0, 1, ...),
optionally across the values of one or more keys (``--across curve.name=quartic-small|star``,
repeatable: every combination); its
runs are trials of the sweep machinery (:func:`~curvetrack.studies.sweep.run_trials`, dask), each
stored as it finishes under ``trials/``. The study itself is an Optuna SQLite file
(``study.db``): a study run again resumes, an interrupted Optuna trial is asked again with the same
settings (its finished runs are found on disk), and no finished trial is repeated.

When every trial is done, the chosen setting (:func:`choose`: among the feasible Pareto trials,
the most seeds on the curve, then the earliest W < 1, then the smallest W(t_f)) is run on
``held_out`` other seeds (the base seed + 1000, 1001, ...), beside the base scenario's own
settings on the same seeds; ``tune.json`` holds every score, ``chosen.toml`` is the base scenario
with the chosen settings, and ``report.html`` shows the Pareto front.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from curvetrack.params import ScenarioError
from curvetrack.scenario.load import DOTTED_KEY, apply_overrides, parse_value, read_toml, set_values, validate
from curvetrack.storage import write_json_atomic
from curvetrack.studies.sweep import Trial, settings_digest, close, connect, run_trials, stored_metrics

__all__ = ["OBJECTIVES", "Objective", "Parameter", "TuneSpec", "Score", "load_tune", "parse_parameter", "run_tune",
           "default_space", "choose", "score_runs", "HELD_OUT_OFFSET"]

HELD_OUT_OFFSET = 1000  # held-out seed k is the base seed + HELD_OUT_OFFSET + k
STUDY_NAME = "curvetrack-tune"


@dataclass(frozen=True)
class Objective:
    """One objective: its ``direction`` and how it is read from a trial's runs (``text``)."""

    direction: str
    text: str
    unit: str = ""


OBJECTIVES: dict[str, Objective] = {
    "time_to_W_below_1": Objective("minimize", "median over the runs of the first time W < 1 (a run that never gets "
                                   "there counts twice its duration)", "s"),
    "W_final": Objective("minimize", "median over the runs of W(t_f)"),
    "on_curve": Objective("maximize", "fraction of the runs that end with every robot on the curve"),
    "compute_ms": Objective("minimize", "median over the runs of the compute per robot and cycle", "ms"),
}
DEFAULT_OBJECTIVES = ("time_to_W_below_1", "W_final", "on_curve")
W_CAP = 1e12  # a W(t_f) that is not finite scores this (Optuna needs finite values to rank)


@dataclass(frozen=True)
class Parameter:
    """One searched setting: a dotted scenario ``key`` over [``low``, ``high``] (``log``: on a log
    scale; ``integer``: whole numbers), or over ``choices``."""

    key: str
    low: Optional[float] = None
    high: Optional[float] = None
    log: bool = False
    integer: bool = False
    choices: tuple = ()

    def distribution(self):
        import optuna

        if self.choices:
            return optuna.distributions.CategoricalDistribution(list(self.choices))
        if self.integer:
            return optuna.distributions.IntDistribution(int(self.low), int(self.high), log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def text(self) -> str:
        if self.choices:
            return f"{self.key}={'|'.join(_toml_text(c) for c in self.choices)}"
        return f"{self.key}={self.low:g}:{self.high:g}{':log' if self.log else ''}"

    def holds(self, value) -> bool:
        """Whether ``value`` lies in this parameter's space."""
        if self.choices:
            return value in self.choices
        return isinstance(value, (int, float)) and not isinstance(value, bool) and self.low <= value <= self.high \
            and (not self.integer or float(value).is_integer())


def _toml_text(value) -> str:
    return f'"{value}"' if isinstance(value, str) else str(value)


def _number(text: str, item: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(f"--param {item}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(f"--param {item}: {text!r} is not a finite number")
    return value


def _choices(text: str, option: str, item: str) -> tuple:
    """The values of ``A|B|C``, each read as ``--set`` reads a value (a bare word is a string)."""
    parts = [part.strip() for part in text.split("|")]
    if any(part == "" for part in parts):
        raise ScenarioError(f"{option} {item}: an empty choice")
    try:
        values = tuple(parse_value(part) for part in parts)
    except ValueError as error:
        raise ScenarioError(f"{option} {item}: {error}") from None
    if len(set(map(repr, values))) < len(values):
        raise ScenarioError(f"{option} {item}: a choice is listed twice")
    return values


def parse_parameter(item: str) -> Parameter:
    """``KEY=LOW:HIGH``, ``KEY=LOW:HIGH:log`` (whole numbers when both bounds are) or
    ``KEY=A|B|C``; raises ScenarioError naming the problem."""
    key, sep, rest = item.partition("=")
    key = key.strip()
    if not sep or not DOTTED_KEY.match(key) or not rest.strip():
        raise ScenarioError(f"--param {item}: expected KEY=LOW:HIGH[:log] or KEY=A|B|C (a dotted scenario key)")
    if "|" in rest:
        return Parameter(key, choices=_choices(rest, "--param", item))
    parts = rest.split(":")
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2].strip() != "log"):
        raise ScenarioError(f"--param {item}: expected KEY=LOW:HIGH[:log] or KEY=A|B|C")
    low, high = _number(parts[0].strip(), item), _number(parts[1].strip(), item)
    log = len(parts) == 3
    if low > high:
        raise ScenarioError(f"--param {item}: inverted range (low {low:g} > high {high:g})")
    if low == high:
        raise ScenarioError(f"--param {item}: empty range (low = high = {low:g}); fix the value with --set instead")
    if log and low <= 0:
        raise ScenarioError(f"--param {item}: a log range needs low > 0")
    integer = all(re.fullmatch(r"[+-]?\d+", p.strip()) for p in parts[:2])
    return Parameter(key, low, high, log=log, integer=integer)


def default_space(table: dict) -> tuple[Parameter, ...]:
    """The settings searched when no ``--param`` is given (a DMPC scenario): the weights, the
    reach of the repulsion its scheme uses, the horizon (5, 10 or 15 cycles), the ADMM
    iterations (3 to 12), penalty and reset. Longer horizons and more iterations are left out:
    they multiply a run's compute (a 2 s horizon with 20 iterations made some runs 40 times
    slower than Sec. 5.2's settings) without bringing the robots to the curve sooner."""
    mpc = table.get("mpc", {})
    reach = (Parameter("mpc.eps_s", 0.05, 0.3) if mpc.get("avoidance", "exponential") == "set"
             else Parameter("mpc.zeta", 3.0, 40.0, log=True))
    dt = float(mpc.get("dt", 0.1))
    horizons = tuple(round(k * dt, 10) for k in (5, 10, 15))
    return (Parameter("mpc.eta1", 0.3, 10.0, log=True), Parameter("mpc.eta2", 0.3, 10.0, log=True),
            Parameter("mpc.eta3", 5.0, 500.0, log=True), reach, Parameter("mpc.horizon", choices=horizons),
            Parameter("mpc.admm_iterations", 3, 12, integer=True), Parameter("mpc.rho", 1.0, 16.0, log=True),
            Parameter("mpc.admm_reset", choices=("zero", "previous")))


@dataclass(frozen=True)
class Score:
    """What a setting scored on its runs: each objective's value, the collisions over the runs
    (the constraint: feasible at 0), and the runs' count."""

    values: dict[str, float]
    collisions: int
    runs: int

    @property
    def feasible(self) -> bool:
        return self.collisions == 0

    def to_json(self) -> dict:
        return {"values": self.values, "collisions": self.collisions, "runs": self.runs}


def score_runs(metrics: list[dict], objectives: tuple[str, ...]) -> Score:
    """The score of one setting from its runs' metrics (metrics.json dicts)."""
    def time_to(m):
        value = m.get("time_to_W_below_1")
        return 2.0 * float(m["duration"]) if value is None else float(value)

    def w_final(m):
        value = m.get("W_final")
        return W_CAP if value is None or not math.isfinite(value) else min(float(value), W_CAP)

    readers = {
        "time_to_W_below_1": lambda ms: float(np.median([time_to(m) for m in ms])),
        "W_final": lambda ms: float(np.median([w_final(m) for m in ms])),
        "on_curve": lambda ms: float(np.mean([m.get("robots_off_curve", 1) == 0 and m.get("W_final") is not None
                                              for m in ms])),
        "compute_ms": lambda ms: float(np.median([m.get("compute_ms_per_robot_cycle") or 0.0 for m in ms])),
    }
    values = {name: readers[name](metrics) for name in objectives}
    # a contact with an obstacle counts as a collision: a setting that touches one is infeasible too
    touched = sum(int(m.get("collisions", 0)) + int(m.get("obstacle_collisions", 0) or 0) for m in metrics)
    return Score(values, int(touched), len(metrics))


@dataclass(frozen=True)
class TuneSpec:
    """A validated study: the base scenario (``name``, raw ``table``, ``fingerprint`` of its
    validated settings), ``objectives``, the ``space``, ``trials`` to finish, ``seeds`` per
    setting, ``held_out`` seeds for the final evaluation, and ``across`` (keys and their values:
    every setting is run on each combination)."""

    name: str
    table: dict
    fingerprint: str
    objectives: tuple[str, ...]
    space: tuple[Parameter, ...]
    trials: int
    seeds: int
    held_out: int
    across: tuple[tuple[str, tuple], ...] = ()
    sampler_seed: int = 0
    source: str = ""

    @property
    def directions(self) -> list[str]:
        return [OBJECTIVES[name].direction for name in self.objectives]

    def identity(self) -> dict:
        """What a study file must match to be resumed with this spec."""
        return {"scenario": self.fingerprint, "objectives": list(self.objectives),
                "space": [p.text() for p in self.space], "seeds": self.seeds,
                "across": [[key, [str(v) for v in values]] for key, values in self.across] or None}

    def base_values(self) -> dict:
        """The base scenario's own value of each searched key (defaults included)."""
        settings = validate(self.table).model_dump(mode="json")
        values = {}
        for parameter in self.space:
            node: Any = settings
            for part in parameter.key.split("."):
                node = node.get(part) if isinstance(node, dict) else None
            values[parameter.key] = node
        return values

    def runs(self, values: dict, seeds: range) -> list[Trial]:
        """The sweep trials that score ``values`` on ``seeds`` (offsets from the base seed)."""
        table = set_values(self.table, values)
        label = hashlib.sha256(json.dumps(values, sort_keys=True, default=str).encode()).hexdigest()[:10]
        keys = [key for key, _ in self.across]
        cases = [dict(zip(keys, combination)) for combination in itertools.product(*(v for _, v in self.across))]
        base_seed = int(self.table.get("seed", 0))
        trials = []
        for case in cases:
            for k in seeds:
                scenario = set_values(table, {**case, "seed": base_seed + k})
                trials.append(Trial(f"setting-{label}", {"values": values, **case}, k, scenario,
                                    settings_digest(validate(scenario))))
        return trials


def _validate_key(table: dict, parameter: Parameter, probe) -> None:
    try:
        validate(set_values(table, {parameter.key: probe}))
    except ScenarioError as error:
        raise ScenarioError(f"--param {parameter.text()}: {error}") from None


def load_tune(scenario: str | Path, overrides: list[str] = (), objectives: list[str] = (), params: list[str] = (),
              trials: int = 40, seeds: int = 6, held_out: int = 10, across: list[str] = (),
              sampler_seed: int = 0) -> TuneSpec:
    """Read and validate everything a study needs; raises ScenarioError (one line) on bad input."""
    from curvetrack.scenario.library import resolve

    for name, value, least in (("--trials", trials, 1), ("--seeds", seeds, 1), ("--held-out", held_out, 0)):
        if not isinstance(value, int) or value < least or value > 100000:
            raise ScenarioError(f"{name}: {value} must be a whole number from {least} to 100000")
    path = resolve(str(scenario), "scenario")
    table = apply_overrides(read_toml(path), overrides)
    settings = validate(table)
    if settings.kind != "dmpc":
        raise ScenarioError(f"{path.name}: kind = {settings.kind!r}: tune searches DMPC scenarios (kind = \"dmpc\")")
    names = tuple(objectives) or DEFAULT_OBJECTIVES
    for name in names:
        if name not in OBJECTIVES:
            raise ScenarioError(f"--objective {name}: unknown (known: {', '.join(OBJECTIVES)})")
    if len(set(names)) < len(names):
        raise ScenarioError("--objective: an objective is listed twice")
    space = tuple(parse_parameter(item) for item in params) or default_space(table)
    keys = [p.key for p in space]
    if len(set(keys)) < len(keys):
        raise ScenarioError(f"--param: a key is searched twice ({', '.join(sorted(k for k in keys if keys.count(k) > 1))})")
    for parameter in space:
        if parameter.key in ("seed", "kind"):
            raise ScenarioError(f"--param {parameter.text()}: the seed and kind are not settings to tune")
        probes = parameter.choices or (parameter.low, parameter.high)
        for probe in probes:
            _validate_key(table, parameter, int(probe) if parameter.integer else probe)
    pairs = tuple(_parse_across(item, table) for item in across)
    for item, (key, _) in zip(across, pairs):
        if key in keys:
            raise ScenarioError(f"--across {item}: {key} is also searched (--param)")
    if len({key for key, _ in pairs}) < len(pairs):
        raise ScenarioError("--across: a key is given twice")
    fingerprint = settings_digest(settings)
    return TuneSpec(name=str(table.get("name") or path.stem), table=table, fingerprint=fingerprint, objectives=names,
                    space=space, trials=trials, seeds=seeds, held_out=held_out, across=pairs,
                    sampler_seed=int(sampler_seed), source=str(path))


def _parse_across(item: str, table: dict) -> tuple[str, tuple]:
    key, sep, rest = item.partition("=")
    if not sep or not DOTTED_KEY.match(key.strip()) or not rest.strip():
        raise ScenarioError(f"--across {item}: expected KEY=A|B|C")
    values = _choices(rest, "--across", item)
    for value in values:
        try:
            validate(set_values(table, {key.strip(): value}))
        except ScenarioError as error:
            raise ScenarioError(f"--across {item}: {error}") from None
    return key.strip(), values


# -- the study ----------------------------------------------------------------------------------------------------

def _storage(path: Path):
    import optuna

    return optuna.storages.RDBStorage(f"sqlite:///{path.resolve()}")


def check_study(spec: TuneSpec, path: Path) -> None:
    """Refuse (ScenarioError) a study file made for another scenario, space, objectives or seeds.
    Reads only; a missing file is fine (a new study)."""
    if not path.exists():
        return
    import optuna

    try:
        study = optuna.load_study(study_name=STUDY_NAME, storage=_storage(path))
    except Exception as error:  # noqa: BLE001 - any unreadable file is refused in one line
        raise ScenarioError(f"{path}: not a curvetrack study ({type(error).__name__})") from None
    theirs = study.user_attrs.get("identity")
    if theirs is None:
        raise ScenarioError(f"{path}: not a curvetrack study (no identity)")
    mine = spec.identity()
    if theirs.get("across") and isinstance(theirs["across"][0], str):  # one key, as the first studies wrote it
        theirs = {**theirs, "across": [theirs["across"]]}
    for key in ("scenario", "objectives", "space", "seeds", "across"):
        if theirs.get(key) != mine[key]:
            what = "another scenario (or other --set values)" if key == "scenario" else f"other {key}"
            raise ScenarioError(f"{path}: this study belongs to {what} ({key}: {theirs.get(key)} here, "
                                f"{mine[key]} asked); choose another --out or --study")


def _sampler(spec: TuneSpec):
    import warnings

    import optuna

    with warnings.catch_warnings():  # multivariate TPE: still marked experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=spec.sampler_seed, multivariate=True,
                                          n_startup_trials=min(10, max(1, spec.trials // 4)))


def open_study(spec: TuneSpec, path: Path):
    """Create or resume the study; an interrupted (RUNNING) trial is closed as failed and asked
    again with the same settings, a new study's first trial is the base scenario's own settings
    (when they lie in the space)."""
    import optuna
    from optuna.trial import TrialState

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    study = optuna.create_study(study_name=STUDY_NAME, storage=_storage(path), load_if_exists=True,
                                directions=spec.directions, sampler=_sampler(spec))
    if new:
        study.set_user_attr("identity", spec.identity())
        base = spec.base_values()
        if all(p.holds(base[p.key]) for p in spec.space):
            study.enqueue_trial(base, user_attrs={"base": True})
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(trial.number, state=TrialState.FAIL)
        study.enqueue_trial(trial.params, user_attrs={"asked_again": trial.number})
    return study


@dataclass
class TuneOutcome:
    """What a finished study gives: the chosen trial, its scores on the tuning and held-out
    seeds, the base settings' score on the held-out seeds, and the files written."""

    chosen: Optional[int]
    params: dict
    tuning: Optional[Score]
    held_out: Optional[Score]
    base_held_out: Optional[Score]
    files: list[Path] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)


def _evaluate(client, spec: TuneSpec, values: dict, seeds: range, out: Path, failures: list):
    """The score of ``values`` on ``seeds``: the runs not stored yet are run; None if one failed."""
    runs = spec.runs(values, seeds)
    pending = [run for run in runs if stored_metrics(out, run) is None]
    if pending:
        run_trials(client, pending, out, failures=failures)
    metrics = [stored_metrics(out, run) for run in runs]
    if any(m is None for m in metrics):
        return None
    return score_runs(metrics, spec.objectives)


def choose(trials, objectives: tuple[str, ...]):
    """The chosen trial among the feasible Pareto-optimal ones (a list of FrozenTrial): the most
    runs on the curve, then the earliest W < 1, then the smallest W(t_f), then the least compute
    (over the objectives the study has), then the lowest trial number. None if none is feasible."""
    feasible = [t for t in trials if t.values is not None and t.user_attrs.get("collisions", 1) == 0]
    if not feasible:
        return None
    priority = [name for name in ("on_curve", "time_to_W_below_1", "W_final", "compute_ms") if name in objectives]

    def key(trial):
        values = dict(zip(objectives, trial.values))
        return tuple(-values[n] if OBJECTIVES[n].direction == "maximize" else values[n] for n in priority) + \
            (trial.number,)

    front = _pareto(feasible, objectives)
    return min(front, key=key)


def _pareto(trials, objectives: tuple[str, ...]):
    signs = np.array([-1.0 if OBJECTIVES[n].direction == "maximize" else 1.0 for n in objectives])
    values = np.array([t.values for t in trials], dtype=float) * signs
    dominated = np.array([np.any(np.all(values <= v, axis=1) & np.any(values < v, axis=1)) for v in values])
    return [t for t, d in zip(trials, dominated) if not d]


def run_tune(spec: TuneSpec, out: Path, study_path: Optional[Path] = None, workers: int = 2,
             scheduler: Optional[str] = None, echo: Callable[[str], None] = print,
             progress: Optional[Callable[[int, int], None]] = None) -> TuneOutcome:
    """Finish the study's trials (resuming what is stored), then choose, evaluate on the
    held-out seeds and write tune.json, chosen.toml, pareto.png and report.html under ``out``."""
    from optuna.trial import TrialState

    out = Path(out)
    study_path = Path(study_path) if study_path is not None else out / "study.db"
    check_study(spec, study_path)
    study = open_study(spec, study_path)
    distributions = {p.key: p.distribution() for p in spec.space}
    failed: list[str] = []
    finished = lambda: len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)))  # noqa: E731
    echo(f"tune {spec.name}: {spec.trials} trials of {spec.seeds} seeds"
         f"{''.join(f' x {len(values)} {key}' for key, values in spec.across)}, {finished()} finished, "
         f"study {study_path}")
    cluster, client = connect(scheduler, workers)
    try:
        attempts = 0
        while finished() < spec.trials and attempts < 2 * spec.trials:
            attempts += 1
            trial = study.ask(distributions)
            values = {key: _plain(trial.params[key]) for key in distributions}
            failures: list[str] = []
            score = _evaluate(client, spec, values, range(spec.seeds), out, failures)
            if score is None:
                study.tell(trial, state=TrialState.FAIL)
                failed.extend(failures)
                echo(f"  trial {trial.number}: failed ({failures[0] if failures else 'a run is missing'})")
                continue
            trial.set_constraint("collisions", float(score.collisions))  # feasible at 0 (Optuna: <= 0)
            trial.set_user_attr("collisions", score.collisions)
            trial.set_user_attr("runs", score.runs)
            study.tell(trial, [score.values[name] for name in spec.objectives])
            echo(f"  trial {trial.number} ({finished()}/{spec.trials}): {_describe(score)}")
            if progress:
                progress(finished(), spec.trials)
        outcome = _conclude(client, spec, study, out, failed)
    finally:
        close(client, cluster)
    return outcome


def _plain(value):
    return value.item() if isinstance(value, np.generic) else value


def _describe(score: Score) -> str:
    parts = [f"{name} {score.values[name]:.4g}{OBJECTIVES[name].unit}" for name in score.values]
    return ", ".join(parts) + f", collisions {score.collisions}"


def _conclude(client, spec: TuneSpec, study, out: Path, failed: list[str]) -> TuneOutcome:
    from optuna.trial import TrialState

    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    best = choose(complete, spec.objectives)
    held = range(HELD_OUT_OFFSET, HELD_OUT_OFFSET + spec.held_out)
    base_values = spec.base_values()
    chosen_score = held_score = base_score = None
    params: dict = {}
    if best is not None:
        params = {key: _plain(best.params[key]) for key in best.params}
        chosen_score = Score(dict(zip(spec.objectives, best.values)), best.user_attrs["collisions"],
                             best.user_attrs["runs"])
        if spec.held_out:
            held_score = _evaluate(client, spec, params, held, out, failed)
            base_score = _evaluate(client, spec, base_values, held, out, failed)
    from curvetrack.views.html import tune_page
    from curvetrack.views.plots import plot_pareto

    summary = _summary(spec, complete, best, params, chosen_score, held_score, base_values, base_score)
    files = [out / "tune.json"]
    write_json_atomic(files[0], summary)
    if best is not None:
        files.append(write_chosen(spec, params, out / "chosen.toml", best.number, chosen_score))
    rows = [[t.number, *t.values, t.user_attrs.get("collisions", 0)] for t in complete]
    front = {t.number for t in _pareto([t for t in complete if t.user_attrs.get("collisions", 1) == 0],
                                       spec.objectives)} if complete else set()
    if rows:
        files.append(plot_pareto(spec.objectives, rows, front, None if best is None else best.number, out / "pareto.png"))
    files.append(tune_page(summary, out / "report.html", [p for p in files if p.suffix == ".png"]))
    return TuneOutcome(None if best is None else best.number, params, chosen_score, held_score, base_score, files,
                       failed)


def _summary(spec, complete, best, params, chosen_score, held_score, base_values, base_score) -> dict:
    return {
        "name": spec.name, "scenario": spec.source, "base_scenario": spec.table, "identity": spec.identity(),
        "objectives": list(spec.objectives),
        "objective_texts": {n: OBJECTIVES[n].text for n in spec.objectives}, "trials_finished": len(complete),
        "seeds": spec.seeds, "held_out_seeds": spec.held_out, "held_out_offset": HELD_OUT_OFFSET,
        "across": spec.identity()["across"],
        "trials": [{"number": t.number, "params": {k: _plain(v) for k, v in t.params.items()},
                    "values": dict(zip(spec.objectives, t.values)), "collisions": t.user_attrs.get("collisions"),
                    "base": bool(t.user_attrs.get("base", False))} for t in complete],
        "chosen": None if best is None else {"number": best.number, "params": params,
                                             "tuning": chosen_score.to_json(),
                                             "held_out": None if held_score is None else held_score.to_json()},
        "base": {"params": base_values, "held_out": None if base_score is None else base_score.to_json()},
    }


def write_chosen(spec: TuneSpec, params: dict, path: Path, number: int, score: Score) -> Path:
    """The base scenario with the chosen settings, as a scenario file (TOML)."""
    import tomli_w

    from curvetrack.storage import atomic_path

    table = set_values(spec.table, params)
    header = (f"# written by `curvetrack tune {Path(spec.source).name}`: trial {number} of the study, the chosen "
              f"settings\n# ({', '.join(f'{k} = {_toml_text(v)}' for k, v in params.items())})\n"
              f"# scored on seeds {table.get('seed', 0)} + 0..{spec.seeds - 1}: {_describe(score)}\n")
    with atomic_path(path) as temporary:
        Path(temporary).write_text(header + tomli_w.dumps(table), encoding="utf-8")
    return path
