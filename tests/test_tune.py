"""``curvetrack tune``: parameters, scores and the chosen trial against hand-made truths; a tiny
study run, interrupted, resumed without repeating a finished trial, and its chosen settings
reproducing their score; bad input refused in one line with nothing written; ``mpc.tuning``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from curvetrack.params import ScenarioError
from curvetrack.scenario.dmpc import TUNED
from curvetrack.scenario.load import load_scenario, validate
from curvetrack.studies.tune import (
    OBJECTIVES,
    Parameter,
    choose,
    load_tune,
    parse_parameter,
    run_tune,
    score_runs,
)

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")
BASELINE = "dmpc-baseline"  # gives no mpc.avoidance: the tuned scheme applies
TINY = ["duration=1.0", "robots.count=3"]
SPACE = ["mpc.eta3=10:100:log", "mpc.admm_iterations=2:6"]


def test_parameters_parse_to_their_spaces():
    assert parse_parameter("mpc.eta3=1:1000:log") == Parameter("mpc.eta3", 1.0, 1000.0, log=True, integer=True)
    assert parse_parameter("mpc.eps_s=0.05:0.3") == Parameter("mpc.eps_s", 0.05, 0.3)
    assert parse_parameter("mpc.admm_reset=zero|previous").choices == ("zero", "previous")
    assert parse_parameter("mpc.horizon=0.5|1.0").choices == (0.5, 1.0)
    assert parse_parameter("mpc.admm_iterations=3:20").integer
    for bad, why in (("mpc.eta3=5:5", "empty range"), ("mpc.eta3=9:1", "inverted range"),
                     ("mpc.eta3=0:1:log", "log range"), ("mpc.eta3", "expected KEY"), ("mpc.eta3=a:b", "not a number"),
                     ("mpc.eta3=1:nan", "finite"), ("mpc.eta3=1:2:cubic", "expected KEY"), ("=1:2", "expected KEY"),
                     ("mpc.apply=z|z", "twice")):
        with pytest.raises(ScenarioError, match=why):
            parse_parameter(bad)


def test_a_parameter_holds_only_its_own_values():
    p = Parameter("mpc.eta3", 1.0, 10.0)
    assert p.holds(1.0) and p.holds(10.0) and not p.holds(10.5) and not p.holds("x") and not p.holds(True)
    assert Parameter("mpc.admm_iterations", 3, 20, integer=True).holds(5)
    assert not Parameter("mpc.admm_iterations", 3, 20, integer=True).holds(5.5)


def test_scores_are_the_documented_medians_and_fractions():
    runs = [{"time_to_W_below_1": 10.0, "W_final": 1e-3, "robots_off_curve": 0, "collisions": 0, "duration": 40.0,
             "compute_ms_per_robot_cycle": 0.2},
            {"time_to_W_below_1": None, "W_final": 5.0, "robots_off_curve": 2, "collisions": 1, "duration": 40.0,
             "compute_ms_per_robot_cycle": 0.4},
            {"time_to_W_below_1": 14.0, "W_final": None, "robots_off_curve": 0, "collisions": 0, "duration": 40.0,
             "compute_ms_per_robot_cycle": 0.3}]
    score = score_runs(runs, tuple(OBJECTIVES))
    assert score.values["time_to_W_below_1"] == 14.0  # median of 10, 80 (never: twice the duration), 14
    assert score.values["W_final"] == 5.0  # median of 1e-3, 5, the cap
    assert score.values["on_curve"] == pytest.approx(1 / 3)  # a W that is not finite is not on the curve
    assert score.values["compute_ms"] == pytest.approx(0.3)
    assert score.collisions == 1 and score.runs == 3 and not score.feasible


class _Trial:
    def __init__(self, number, values, collisions=0):
        self.number, self.values, self.user_attrs = number, values, {"collisions": collisions}


def test_the_chosen_trial_is_the_feasible_pareto_one_with_most_on_the_curve_then_fastest():
    objectives = ("time_to_W_below_1", "W_final", "on_curve")
    trials = [_Trial(0, [5.0, 1e-9, 1.0], collisions=3),  # best in everything, but it collided
              _Trial(1, [12.0, 1e-6, 0.9]),
              _Trial(2, [10.0, 1e-3, 1.0]),
              _Trial(3, [11.0, 1e-8, 1.0]),
              _Trial(4, [13.0, 1e-2, 1.0])]  # dominated by 2 and 3
    assert choose(trials, objectives).number == 2
    assert choose([trials[0]], objectives) is None


def _spec(tmp_path, trials=2, **extra):
    return load_tune(SMALL, TINY, params=SPACE, trials=trials, seeds=1, held_out=1, **extra)


def test_a_study_resumes_without_repeating_a_finished_trial_and_its_choice_reproduces(tmp_path):
    out = tmp_path / "study"

    def stop_after_one(done, total):
        if done == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_tune(_spec(tmp_path, trials=3), out, workers=1, echo=lambda s: None, progress=stop_after_one)
    runs_after_one = sorted(out.glob("trials/*/*.json"))
    assert len(runs_after_one) == 1  # one trial of one seed finished and stored

    import optuna

    study = optuna.load_study(study_name="curvetrack-tune", storage=f"sqlite:///{out / 'study.db'}")
    first = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert len(first) == 1 and first[0].user_attrs.get("base")  # the first trial is the scenario's own settings

    lines: list[str] = []
    outcome = run_tune(_spec(tmp_path, trials=3), out, workers=1, echo=lines.append)
    assert "1 finished" in lines[0]
    study = optuna.load_study(study_name="curvetrack-tune", storage=f"sqlite:///{out / 'study.db'}")
    complete = [t for t in study.trials if t.state.name == "COMPLETE"]
    assert len(complete) == 3
    assert complete[0].number == first[0].number and complete[0].values == first[0].values
    settings = {json.dumps(t.params, sort_keys=True) for t in complete}
    tuning_runs = [p for p in out.glob("trials/*/*.json") if json.loads(p.read_text())["trial"] == 0]
    assert len(tuning_runs) == len(settings)  # no setting was run twice on a seed
    summary = json.loads((out / "tune.json").read_text())
    assert summary["trials_finished"] == 3 and summary["chosen"]["number"] == outcome.chosen
    for name in ("chosen.toml", "pareto.png", "report.html"):
        assert (out / name).is_file()
    assert "Pareto front" in (out / "report.html").read_text()

    # the chosen settings, run again from chosen.toml on the tuning seed, score what the study recorded
    from curvetrack.experiments.runner import run_scenario

    chosen = load_scenario(str(out / "chosen.toml"))
    assert chosen.mpc.admm_iterations == outcome.params["mpc.admm_iterations"]
    again = score_runs([run_scenario(chosen).metrics.to_json()], _spec(tmp_path).objectives)
    assert again.values == outcome.tuning.values and again.collisions == outcome.tuning.collisions


@pytest.mark.parametrize("args, key", [
    (["--objective", "speed"], "--objective speed"),
    (["--param", "mpc.nope=1:2"], "mpc.nope"),
    (["--param", "mpc.eta3=5:5"], "empty range"),
    (["--param", "mpc.eta3=9:1"], "inverted range"),
    (["--param", "mpc.horizon=0.25|1.0"], "mpc.horizon"),
    (["--trials", "0"], "--trials"),
    (["--seeds", "0"], "--seeds"),
    (["--across", "curve.name=nowhere"], "--across"),
])
def test_bad_tune_input_is_refused_in_one_line_and_nothing_is_written(args, key, tmp_path, refused_in_one_line):
    out = tmp_path / "out"
    refused_in_one_line(["tune", SMALL, "--out", str(out), *args], key, out)


def test_a_study_of_another_scenario_is_refused(tmp_path, refused_in_one_line, run_main):
    out = tmp_path / "mine"
    run_tune(_spec(tmp_path, trials=1), out, workers=1, echo=lambda s: None)
    before = sorted(p.name for p in out.iterdir())
    code, _, err = run_main(["tune", SMALL, "--out", str(out), "--set", "duration=1.0", "--set", "robots.count=4",
                             "--param", SPACE[0], "--param", SPACE[1], "--seeds", "1", "--held-out", "1"])
    assert code == 2 and "belongs to another scenario" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in out.iterdir()) == before


def test_tuned_settings_fill_only_what_the_file_does_not_give():
    tuned = load_scenario(BASELINE, ['mpc.tuning="tuned"'])
    plain = load_scenario(BASELINE)
    for key, value in TUNED["single"].items():
        assert getattr(tuned.mpc, key) == pytest.approx(value) if isinstance(value, float) else getattr(tuned.mpc, key) == value
    assert tuned.mpc.theta_d == plain.mpc.theta_d
    kept = load_scenario(BASELINE, ['mpc.tuning="tuned"', "mpc.admm_iterations=7"])
    assert kept.mpc.admm_iterations == 7
    double = load_scenario(BASELINE, ['mpc.tuning="tuned"', 'robots.dynamics="double"'])
    for key, value in TUNED["double"].items():
        assert getattr(double.mpc, key) == pytest.approx(value) if isinstance(value, float) else getattr(double.mpc, key) == value


def test_tuned_settings_are_scaled_once():
    scaled = load_scenario(BASELINE, ['mpc.tuning="tuned"', "scale.length=2.0", "scale.speed=0.5"])
    unit = load_scenario(BASELINE, ['mpc.tuning="tuned"'])
    assert scaled.mpc.horizon == pytest.approx(unit.mpc.horizon * 4.0)  # time unit L / S
    assert scaled.mpc.eps_s == pytest.approx(unit.mpc.eps_s * 2.0)
    assert scaled.mpc.admm_iterations == unit.mpc.admm_iterations


def test_a_trial_interrupted_mid_way_is_asked_again_with_the_same_settings(tmp_path, monkeypatch):
    import optuna

    import curvetrack.studies.tune as tune

    out, real, calls = tmp_path / "study", tune.run_trials, []

    def interrupted_second(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(tune, "run_trials", interrupted_second)
    with pytest.raises(KeyboardInterrupt):
        run_tune(_spec(tmp_path, trials=2), out, workers=1, echo=lambda s: None)
    storage = f"sqlite:///{out / 'study.db'}"
    running = [t for t in optuna.load_study(study_name="curvetrack-tune", storage=storage).trials
               if t.state.name == "RUNNING"]
    assert len(running) == 1
    monkeypatch.setattr(tune, "run_trials", real)
    run_tune(_spec(tmp_path, trials=2), out, workers=1, echo=lambda s: None)
    trials = optuna.load_study(study_name="curvetrack-tune", storage=storage).trials
    again = [t for t in trials if t.user_attrs.get("asked_again") == running[0].number]
    assert len(again) == 1 and again[0].state.name == "COMPLETE" and again[0].params == running[0].params
    assert trials[running[0].number].state.name == "FAIL"


@pytest.mark.parametrize("avoidance, reach", [("set", "mpc.eps_s"), ("exponential", "mpc.zeta")])
def test_the_default_space_holds_the_dissertation_settings(avoidance, reach):
    spec = load_tune(SMALL, [f'mpc.avoidance="{avoidance}"'], trials=1, seeds=1, held_out=0)
    assert reach in [p.key for p in spec.space]
    base = spec.base_values()
    assert all(p.holds(base[p.key]) for p in spec.space), base  # so a new study's trial 0 is Sec. 5.2's


def test_tuned_settings_of_another_scheme_are_refused_in_one_line(tmp_path, refused_in_one_line):
    out = tmp_path / "out"
    refused_in_one_line(["run", SMALL, "--out", str(out), "--set", 'mpc.tuning="tuned"', "--set",
                         'mpc.avoidance="exponential"'], "mpc.tuning", out)


def test_across_several_keys_runs_every_combination():
    spec = load_tune(BASELINE, TINY, params=SPACE, trials=1, seeds=2, held_out=0,
                     across=["curve.name=quartic-small|star", "robots.count=2|3"])
    runs = spec.runs(spec.base_values(), range(spec.seeds))
    combos = {(r.scenario["curve"]["name"], r.scenario["robots"]["count"], r.scenario["seed"]) for r in runs}
    assert len(runs) == len(combos) == 2 * 2 * 2
    assert len({r.digest for r in runs}) == 8
    with pytest.raises(ScenarioError, match="given twice"):
        load_tune(BASELINE, TINY, params=SPACE, across=["robots.count=2|3", "robots.count=3|4"])


def test_a_chosen_setting_that_collides_on_held_out_seeds_is_warned_about(tmp_path, run_main, monkeypatch):
    import curvetrack.studies.tune as tune

    def outcome(spec, out, *args, **kwargs):
        scores = {name: 1.0 for name in spec.objectives}
        return tune.TuneOutcome(3, {"mpc.eta3": 20.0}, tune.Score(scores, 0, 1), tune.Score(scores, 2, 4),
                                tune.Score(scores, 0, 4))

    monkeypatch.setattr(tune, "run_tune", outcome)
    code, out, err = run_main(["tune", SMALL, "--out", str(tmp_path / "t"), *sum((["--set", s] for s in TINY), []),
                               *sum((["--param", p] for p in SPACE), [])])
    assert code == 0 and "chosen: trial 3" in out
    assert "collided on the held-out seeds (collisions 2 in 4 runs)" in err and len(err.strip().splitlines()) == 1
