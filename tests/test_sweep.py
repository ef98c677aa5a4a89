"""Sweeps: table, figures, collisions per configuration; an interrupted sweep resumes and loses nothing."""

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from curvetrack.studies.sweep import load_sweep, run_sweep
from curvetrack.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "scenarios" / "dmpc-distributed-big.toml"


def write_sweep(folder: Path, trials: int, duration: float) -> Path:
    path = folder / "tiny.toml"
    path.write_text(
        f'name = "tiny"\nbase = "{BASE.as_posix()}"\nseed = 5\n'
        f'set = {{ "duration" = {duration}, "robots.count" = 4 }}\n'
        '[grid]\n"mpc.avoidance" = ["exponential", "set"]\n'
        f'[[series]]\nlabel = "single"\ntrials = {trials}\nset = {{ "robots.dynamics" = "single" }}\n'
    )
    return path


def test_the_dissertation_sweeps_validate():
    for name, per_series in (("fig5-12", {"single": 30, "double": 15}), ("fig5-14", {"single": 30, "double": 15})):
        spec = load_sweep(ROOT / "sweeps" / f"{name}.toml")
        for series, trials in per_series.items():
            mine = [t for t in spec.trials if t.labels["series"] == series]
            assert len(mine) == trials * 2 * 3  # avoidance x horizon
        horizons = {t.labels["mpc.horizon"] for t in spec.trials}
        assert horizons == {0.3, 0.5, 1.0}


def test_bad_sweep_is_refused(tmp_path):
    path = write_sweep(tmp_path, 1, 0.2)
    path.write_text(path.read_text().replace('"mpc.avoidance" = ["exponential", "set"]', '"mpc.horizon" = [0.25]'))
    with pytest.raises(ScenarioError, match="mpc.horizon: 0.25 s is not a whole number"):
        load_sweep(path)


def test_small_sweep_writes_table_and_figures(tmp_path):
    spec = load_sweep(write_sweep(tmp_path, 2, 0.3))
    out = tmp_path / "out"
    summary = run_sweep(spec, out, workers=2, echo=lambda s: None)
    with open(out / "results.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4
    assert {r["avoidance"] for r in rows} == {"exponential", "set"}
    with open(out / "collisions.csv") as handle:
        table = list(csv.DictReader(handle))
    assert [int(r["trials_done"]) for r in table] == [2, 2]
    for figure in ("box_W_final_single.png", "box_solve_time_single.png"):
        assert (out / figure).stat().st_size > 1000
    assert "single set" in summary
    # paired trials: trial k has the same seed (initial positions) in every configuration
    seeds = {(r["trial"], r["seed"]) for r in rows}
    assert seeds == {("0", "5"), ("1", "6")}
    # a summary that cannot be completed leaves the previous one as it was (issue 30): one line, the trials kept
    import errno

    import curvetrack.studies.sweep as sweep_module
    from curvetrack.storage import SaveError

    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}

    def full(path, rows):
        raise OSError(errno.ENOSPC, "No space left on device")

    original, sweep_module.write_csv_atomic = sweep_module.write_csv_atomic, full
    try:
        with pytest.raises(SaveError, match="No space left on device.*as they were"):
            sweep_module.summarize(spec, out)
    finally:
        sweep_module.write_csv_atomic = original
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert not [p for p in (*out.iterdir(), *out.parent.iterdir()) if p.name.startswith(".curvetrack-")]


def test_interrupted_sweep_resumes_without_redoing_finished_trials(tmp_path):
    # Enough trials that the Ctrl-C, sent when the first is stored, comes before the last however
    # fast the runs are.
    trials = 12
    total = 2 * trials
    path = write_sweep(tmp_path, trials, 3.0)
    out = tmp_path / "out"
    command = [sys.executable, "-m", "curvetrack.cli", "sweep", str(path), "--out", str(out), "--workers", "1"]
    # Ctrl-C's own disposition in the child: a test suite started in the background (`make test &`
    # from a script) has SIGINT ignored, the child would inherit that and never stop.
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 180
    try:
        while time.monotonic() < deadline and len(list(out.glob("trials/*/*.json"))) < 1:
            time.sleep(0.2)
        finished = sorted(out.glob("trials/*/*.json"))
        assert finished, "no trial finished in time"
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            _, err = proc.communicate()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    # one line, no traceback from the workers or the cluster (it printed 46 lines)
    assert proc.returncode == 130, err
    assert err.decode().strip().splitlines() == [
        f"curvetrack: sweep interrupted; every finished trial is kept in {out}/ (run it again to resume)"]
    finished = sorted(out.glob("trials/*/*.json"))
    assert 1 <= len(finished) < total, "the interruption came too late to test resuming"
    stamps = {p: p.stat().st_mtime_ns for p in finished}
    again = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(finished)} already stored, {total - len(finished)} to run" in again.stdout
    assert len(list(out.glob("trials/*/*.json"))) == total
    assert all(p.stat().st_mtime_ns == stamp for p, stamp in stamps.items())
    assert not list(out.glob("trials/*/*.tmp"))


def test_sweep_on_an_existing_scheduler(tmp_path):
    from distributed import LocalCluster

    spec = load_sweep(write_sweep(tmp_path, 1, 0.2))
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=":0") as cluster:
        lines = []
        run_sweep(spec, tmp_path / "out", scheduler=cluster.scheduler_address, echo=lines.append)
    assert "2 to run" in lines[0]
    assert len(list((tmp_path / "out").glob("trials/*/*.json"))) == 2


def test_a_failing_trial_is_reported_and_left_for_the_next_run(tmp_path):
    path = write_sweep(tmp_path, 1, 0.2)
    # 40 robots 0.8 m apart cannot be placed in a 1 m box: the trial fails inside the worker.
    path.write_text(path.read_text().replace('"robots.count" = 4', '"robots.count" = 40, "robots.start_box" = [0.0, 1.0, 0.0, 1.0]'))
    spec = load_sweep(path)
    failures = []
    summary = run_sweep(spec, tmp_path / "out", workers=1, echo=lambda s: None, failures=failures)
    assert len(failures) == 2
    assert summary.count("FAILED (will be retried on the next run)") == 2
    assert "40 robots 0.8 m apart cannot fit" in summary
    assert not list((tmp_path / "out").glob("trials/*/*.json"))


def test_report_tables(tmp_path):
    import curvetrack as ct

    spec = load_sweep(write_sweep(tmp_path, 1, 0.2))
    run_sweep(spec, tmp_path / "out", workers=1, echo=lambda s: None)
    table = ct.markdown([(tmp_path / "out", ct.load(tmp_path / "out"))]).splitlines()[2:]
    assert len(table) == 4 and table[2].startswith("| single exponential")
    from curvetrack.experiments.runner import run_scenario as run_dmpc
    from curvetrack.scenario import validate

    run = run_dmpc(validate({"kind": "dmpc", "duration": 0.2, "curve": {"name": "circle"}, "robots": {"count": 3}}))
    run.save(tmp_path / "run", plots=False)
    lines = ct.markdown([(tmp_path / "run", ct.load(tmp_path / "run"))]).splitlines()
    assert len(lines) == 3 and "| run | 3 | single |" in lines[2]


QUAD4, FIGURE_EIGHT = ROOT / "scenarios" / "quad-4.toml", ROOT / "scenarios" / "quad-figure-eight.toml"


def test_a_cascade_sweep_perturbs_the_starts_pairs_the_trials_and_counts_lost_vehicles(tmp_path):
    import curvetrack as ct
    from curvetrack.experiments.cascade import build_cascade_config
    from curvetrack.scenario import validate

    path = tmp_path / "quad.toml"
    path.write_text(f'name = "quad"\nbase = "{QUAD4.as_posix()}"\nseed = 3\n'
                    'set = { "duration" = 0.5, "robots.start_perturbation" = 0.05 }\n'
                    '[grid]\n"plant.mass_scale" = [1.0, 1.2]\n'
                    '[[series]]\nlabel = "robust"\ntrials = 2\n')
    spec = load_sweep(path)
    assert spec.kind == "cascade" and len(spec.trials) == 4
    starts = {(t.configuration, t.index): build_cascade_config(validate(t.scenario)).initial_positions for t in spec.trials}
    nominal = build_cascade_config(validate({**spec.trials[0].scenario, "robots": {
        **spec.trials[0].scenario["robots"], "start_perturbation": 0.0}})).initial_positions
    moved = np.linalg.norm(starts["series=robust_mass_scale=1.0", 0] - nominal, axis=1)
    assert np.all((moved > 0) & (moved <= 0.05))  # within the ball
    np.testing.assert_array_equal(starts["series=robust_mass_scale=1.0", 1], starts["series=robust_mass_scale=1.2", 1])
    assert not np.allclose(starts["series=robust_mass_scale=1.0", 0], starts["series=robust_mass_scale=1.0", 1])
    out = tmp_path / "out"
    summary = run_sweep(spec, out, workers=2, echo=lambda s: None)
    with open(out / "results.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4 and {"lost_vehicles", "W_final", "collisions", "first_lost_s"} <= set(rows[0])
    with open(out / "collisions.csv") as handle:
        table = list(csv.DictReader(handle))
    assert [r["trials_with_lost_vehicle"] for r in table] == ["0", "0"]
    assert (out / "box_W_final_robust.png").stat().st_size > 1000
    assert "robust mass scale=1.2" in summary
    report = ct.markdown([(out, ct.load(out))]).splitlines()[2:]
    assert "trials with a lost vehicle" in report[0] and len(report) == 4


def test_a_tracking_sweep_over_disturbance_tables_and_their_scale(tmp_path):
    """Grid values may be whole tables (here the list of pulses) as well as numbers."""
    path = tmp_path / "track.toml"
    pulse = '{ axis = "x", shape = "constant", amplitude = 3.0, start = 0.0, end = 10.0 }'
    path.write_text(f'name = "track"\nbase = "{FIGURE_EIGHT.as_posix()}"\nseed = 3\n'
                    'set = { "duration" = 1.0, "simulation.transient" = 0.5 }\n'
                    f'[grid]\n"disturbance" = [[], [{pulse}]]\n"simulation.disturbance_scale" = [1.0, 2.0]\n'
                    '[[series]]\nlabel = "robust"\ntrials = 1\n')
    spec = load_sweep(path)
    assert spec.kind == "tracking" and len(spec.trials) == 4
    out = tmp_path / "out"
    run_sweep(spec, out, workers=1, echo=lambda s: None)
    with open(out / "results.csv") as handle:
        rows = {(r["disturbance"], r["disturbance_scale"]): float(r["max_position_error_m"]) for r in csv.DictReader(handle)}
    assert len(rows) == 4 and rows["[]", "1.0"] == rows["[]", "2.0"]  # nothing to scale
    # The start error (1.12 m) dominates the max; the push shows in the trials' error traces.
    errors = {}
    for trial in spec.trials:
        (stored,) = (out / "trials" / trial.configuration).glob(f"trial-{trial.index:04d}-*.npz")
        with np.load(stored) as data:
            errors[trial.configuration] = data["position_error"][-1, 0]
    pushed = [errors[c] for c in errors if "axis" in c]
    assert len(pushed) == 2 and min(pushed) > max(errors[c] for c in errors if "axis" not in c)
    assert (out / "box_rms_error_steady_robust.png").exists()



def test_the_fidelity_experiments_rerun_the_studies_own_trials(tmp_path):
    """benchmarks/fidelity.py restricts a study to some configurations: each trial it runs has
    the settings (starts and seed included) of the same trial of the whole study."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import fidelity
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    full = {}
    for experiment in fidelity.EXPERIMENTS:
        spec = load_sweep(fidelity.sweep_file(experiment, tmp_path), list(experiment.overrides))
        key = (experiment.study, experiment.overrides)
        if key not in full:
            full[key] = {(t.configuration, t.index): t for t in
                         load_sweep(fidelity.STUDIES[experiment.study], list(experiment.overrides)).trials}
        assert spec.trials, experiment.name
        for trial in spec.trials:
            assert trial.digest == full[key][trial.configuration, trial.index].digest, experiment.name
        kept = {t.labels.get("mpc.avoidance") for t in spec.trials}
        assert kept == set(experiment.grid.get("mpc.avoidance", kept))


def test_a_two_key_grid_is_drawn_in_the_dissertations_layout(tmp_path, monkeypatch):
    """Figs. 5.12/5.14: grouped by the second key (Delta), coloured by the first (the scheme),
    each box noted with its trials with a collision."""
    from curvetrack.views import plots

    drawn = []
    real = plots.boxplot_grouped
    monkeypatch.setattr(plots, "boxplot_grouped", lambda boxes, *a, **k: drawn.append(boxes) or real(boxes, *a, **k))
    path = write_sweep(tmp_path, 1, 0.3)
    path.write_text(path.read_text().replace('"mpc.avoidance" = ["exponential", "set"]',
                                             '"mpc.avoidance" = ["exponential", "set"]\n"mpc.horizon" = [0.3, 0.5]'))
    out = tmp_path / "out"
    run_sweep(load_sweep(path), out, workers=1, echo=lambda s: None)
    assert (out / "box_W_final_single.png").stat().st_size > 1000
    boxes = drawn[0]
    assert [(group, colour) for group, colour, _, _ in boxes] == [
        ("Δ = 0.3 s", "exponential"), ("Δ = 0.5 s", "exponential"), ("Δ = 0.3 s", "set"), ("Δ = 0.5 s", "set")]
    assert all(note == "0/1 collided" and len(values) == 1 for _, _, values, note in boxes)


def test_box_plots_draw_values_over_hundreds_of_decades(tmp_path):
    """A diverging reading (the linear convergence function in the centralized problem reached
    W(t_f) = 2.6e280) once stopped the sweep in matplotlib's log locator; the figures are drawn."""
    from curvetrack.views import plots

    values = np.array([1e-20, 2.3, 4.2, 3.3e63, 3.9e136, 2.6e280])
    plots.boxplot_groups([("a", values), ("b", values[:3])], "W(t_f)", tmp_path / "a.png", log=True)
    plots.boxplot_grouped([("Δ = 0.3 s", "exponential", values, "0/6 collided"), ("Δ = 0.3 s", "set", values[:3], "")],
                          "W(t_f)", tmp_path / "b.png", log=True)
    assert (tmp_path / "a.png").stat().st_size > 1000 and (tmp_path / "b.png").stat().st_size > 1000
