"""Careless and hostile input: every case ends in one line and exit status 2 with nothing
written, or in a correct, labelled result; no input exhausts the machine or loses a run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from curvetrack.cli import main

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")
FOUR = str(ROOT / "scenarios" / "quad-4.toml")
EIGHT = str(ROOT / "scenarios" / "quad-figure-eight.toml")


def cli(argv: list[str], capsys) -> tuple[int, str, str]:
    """Run the console entry point in this process: (exit status, stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as stopped:
        main(argv)
    captured = capsys.readouterr()
    return stopped.value.code, captured.out, captured.err


def refused(argv: list[str], capsys, key: str) -> str:
    code, _, err = cli(argv, capsys)
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("curvetrack: error: "), err
    assert key in lines[0], lines[0]
    return lines[0]


# (what, arguments after "run", the key the refusal names)
RUN_REFUSALS = [
    ("duration overflow", [SMALL, "--set", "duration=1e308"], "duration"),
    ("duration under a cycle", [SMALL, "--set", "duration=1e-300"], "duration"),
    ("duration needing terabytes", [SMALL, "--set", "duration=1e9"], "duration"),
    ("duration needing gigabytes", [SMALL, "--set", "duration=1e6"], "memory"),
    ("horizon of a million seconds", [SMALL, "--set", "mpc.horizon=1e6"], "mpc.horizon"),
    ("horizon of 1000 steps", [SMALL, "--set", "mpc.horizon=100"], "mpc.horizon"),
    ("100 000 robots", [SMALL, "--set", "robots.count=100000"], "robots.count"),
    ("10 000 quadrotors", [FOUR, "--set", "robots.count=10000", "--set", "robots.positions=[]", "--set",
                           "robots.start_box=[-100, 100, -100, 100, 0, 2]"], "robots.count"),
    ("alpha undefined at a start", [SMALL, "--set", 'curve.expr="log(x)+y"'], "robot 1's start"),
    ("alpha imaginary", [SMALL, "--set", 'curve.expr="sqrt(-1)+x"'], "not finite"),
    ("alpha overflowing", [SMALL, "--set", 'curve.expr="x**9**9**9"'], "not finite"),
    ("alpha a division by zero", [SMALL, "--set", 'curve.expr="1/0"'], "curve.expr"),
    ("no zero set", [SMALL, "--set", 'curve.expr="x**2+y**2+1"'], "curve is empty"),
    ("constant zero", [SMALL, "--set", 'curve.expr="0"'], "constant"),
    ("constant one", [SMALL, "--set", 'curve.expr="1"'], "constant"),
    ("positions of 1e308", [SMALL, "--set", "robots.count=2", "--set", "robots.positions=[[1e308, 0], [0, 0]]"],
     "robots.positions"),
    ("identical starts", [SMALL, "--set", "robots.count=2", "--set", "robots.positions=[[1, 1], [1, 1]]"],
     "robots.positions"),
    ("starts 0.1 m apart", [SMALL, "--set", "robots.count=2", "--set", "robots.positions=[[0, 0], [0, 0.1]]"],
     "in collision"),
    ("quadrotor starts in contact", [FOUR, "--set", "robots.positions=[[0, 0, 1], [0, 0.2, 1], [3, 0, 1], [0, 3, 1]]"],
     "robots.positions"),
    ("min_separation below contact", [SMALL, "--set", "robots.min_separation=0.1"], "robots.min_separation"),
    ("theta_d beyond theta_max", [SMALL, "--set", "mpc.theta_d=[5, 0.5]"], "mpc.theta_d"),
    ("range below radius", [SMALL, "--set", "robots.range=0.1"], "robots.range"),
    ("zeta of 1e308", [SMALL, "--set", "mpc.zeta=1e308"], "mpc.zeta"),
    ("zeta overflowing the repulsion", [SMALL, "--set", "mpc.zeta=1e4"], "mpc.zeta"),
    ("cascade surface undefined at a start", [FOUR, "--set", 'curve.alpha1="log(x)+y"'], "vehicle 1's start"),
    ("cascade curve empty", [FOUR, "--set", 'curve.alpha1="x**2+y**2+4"'], "curve.alpha1"),
    ("expression error wording", [SMALL, "--set", 'curve.expr="x+"'], "curve.expr: refused"),
    ("cascade expression wording", [FOUR, "--set", 'curve.alpha1="x+"'], "curve.alpha1: refused"),
    ("a memory limit", [SMALL, "--max-memory", "1M"], "--max-memory"),
    ("a malformed memory limit", [SMALL, "--max-memory", "lots"], "--max-memory"),
    ("a time limit", [SMALL, "--max-time", "0.001"], "--max-time"),
    ("an unknown option", [SMALL, "--bogus"], "--bogus"),
]


@pytest.mark.parametrize("argv, key", [case[1:] for case in RUN_REFUSALS], ids=[case[0] for case in RUN_REFUSALS])
def test_a_bad_run_is_refused_in_one_line_and_writes_nothing(argv, key, tmp_path, capsys):
    out = tmp_path / "out"
    refused(["run", *argv, "--out", str(out)], capsys, key)
    assert not out.exists()


@pytest.mark.parametrize("where", ["", "file", "file/sub", "/dev/null", "/proc/self"])
def test_an_unusable_output_directory_is_refused_before_the_run(where, tmp_path, capsys, monkeypatch):
    from curvetrack.experiments import runner

    def no_run(*args, **kwargs):
        raise AssertionError("the run started before --out was checked")

    monkeypatch.setattr(runner, "prepare_scenario", no_run)
    monkeypatch.setattr(runner, "run_scenario", no_run)
    (tmp_path / "file").write_text("not a directory")
    out = where if where in ("", "/dev/null", "/proc/self") else str(tmp_path / where)
    line = refused(["run", SMALL, "--out", out], capsys, "--out")
    assert ("empty path" in line) if where == "" else (out in line)
    assert (tmp_path / "file").read_text() == "not a directory"


def test_a_run_of_another_kind_leaves_no_stale_figure_and_every_file_has_the_usual_mode(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli(["run", SMALL, "--set", "duration=0.3", "--set", 'mpc.solver="fast"', "--out", str(out)], capsys)[0] == 0
    assert {"theta.png", "solve_time.png", "trajectories.png", "solves.npz"} <= {p.name for p in out.iterdir()}
    assert cli(["run", EIGHT, "--set", "duration=0.5", "--out", str(out)], capsys)[0] == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"metrics.json", "trajectory.npz", "scenario.json", "trajectories_3d.png", "states.png",
                     "tracking_error.png", "inputs.png", "report.html"}
    umask = os.umask(0)
    os.umask(umask)
    assert {oct(p.stat().st_mode & 0o777) for p in out.iterdir()} == {oct(0o666 & ~umask)}
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["duration_requested"] == 0.5


def test_a_temporary_file_left_by_a_killed_save_is_removed_by_the_next_run_and_by_plot(tmp_path, capsys):
    out = tmp_path / "out"
    assert cli(["run", SMALL, "--set", "duration=0.2", "--set", 'mpc.solver="fast"', "--out", str(out)], capsys)[0] == 0
    assert not [p for p in out.iterdir() if p.suffix == ".tmp"], "a save left a temporary file"
    stale = out / ".curvetrack-trajectory.npz.0badf00d.tmp"  # what a SIGKILL during np.savez leaves
    for run in (["run", SMALL, "--set", "duration=0.2", "--set", 'mpc.solver="fast"', "--out", str(out)],
                ["plot", str(out)]):
        stale.write_bytes(b"\0" * 1000)
        os.utime(stale, (time.time() - 3600,) * 2)
        assert cli(run, capsys)[0] == 0
        assert not stale.exists()


def test_sigkill_during_a_save_leaves_the_previous_files_whole(tmp_path):
    """A killed writer never leaves half a file under a final name: whichever run's files are
    there, each is whole (the data loads, every figure decodes); only a temporary file may
    remain, which the next run removes."""
    import matplotlib.image

    from curvetrack.experiments.result import RunResult

    out = tmp_path / "out"
    base = [sys.executable, "-m", "curvetrack.cli", "run", SMALL, "--set", 'mpc.solver="fast"', "--out", str(out)]
    subprocess.run([*base, "--set", "duration=0.3"], check=True, capture_output=True, timeout=300)
    for delay in (0.1, 0.5, 1.0, 1.5):  # the data, then the four figures take about two seconds
        proc = subprocess.Popen([*base, "--set", "duration=400.0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        assert "curvetrack: running" in proc.stderr.readline()
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)  # stop and save what is finished ...
        time.sleep(delay)
        proc.kill()  # ... and die somewhere in the save
        proc.wait(timeout=60)
        result = RunResult.load(out)
        assert result.position.shape[0] == len(result.t)
        for figure in out.glob("*.png"):
            assert matplotlib.image.imread(figure).size > 0, figure


DAMAGE = {
    "truncated npz": lambda d: (d / "trajectory.npz").write_bytes((d / "trajectory.npz").read_bytes()[:200]),
    "random npz": lambda d: (d / "trajectory.npz").write_bytes(np.random.default_rng(0).bytes(4096)),
    "missing key": lambda d: np.savez(d / "trajectory.npz", t=np.arange(3.0)),
    "object arrays": lambda d: np.savez(d / "trajectory.npz", t=np.arange(3.0), position=np.array([{"a": 1}] * 3),
                                        min_pair_distance=np.ones(3), theta=np.ones(2), W=np.ones(3)),
    "mismatched shapes": lambda d: np.savez(d / "trajectory.npz", t=np.arange(3.0), position=np.zeros((5, 2, 2)),
                                            min_pair_distance=np.ones(3), theta=np.ones((2, 2, 2)), W=np.ones(3)),
    "bad JSON": lambda d: (d / "metrics.json").write_text("{not json"),
    "metrics missing keys": lambda d: (d / "metrics.json").write_text("{}"),
    "metrics a list": lambda d: (d / "metrics.json").write_text("[1, 2]"),
    "no scenario.json": lambda d: (d / "scenario.json").unlink(),
    "foreign kind": lambda d: (d / "scenario.json").write_text('{"kind": "submarine"}'),
    "not a directory": None,
}


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("saved") / "run"
    proc = subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", SMALL, "--set", "duration=0.3", "--set",
                           'mpc.solver="fast"', "--no-plots", "--out", str(out)], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_plot_refuses_a_damaged_or_foreign_directory_in_one_line(damage, saved_run, tmp_path, capsys):
    import shutil

    target = tmp_path / "run"
    if DAMAGE[damage] is None:
        target.write_text("a file")
    else:
        shutil.copytree(saved_run, target)
        DAMAGE[damage](target)
    refused(["plot", str(target)], capsys, str(target))


def test_plot_of_an_intact_run_still_works(saved_run, tmp_path, capsys):
    import shutil

    shutil.copytree(saved_run, tmp_path / "run")
    code, out, err = cli(["plot", str(tmp_path / "run")], capsys)
    assert code == 0, err
    assert (tmp_path / "run" / "theta.png").stat().st_size > 1000


def write_sweep(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(f'name = "tiny"\nbase = "{SMALL}"\nseed = 3\nset = {{ "duration" = 0.2, "robots.count" = 3, '
                    '"mpc.solver" = "fast" }\n[grid]\n"mpc.horizon" = [0.3, 0.5]\n[[series]]\nlabel = "s"\ntrials = 2\n')
    return path


@pytest.mark.parametrize("argv, key", [
    (["--trials", "0"], "--trials"),
    (["--workers", "0"], "--workers"),
    (["--scheduler", "tcp://127.0.0.1:1"], "no scheduler answers"),
    (["--scheduler", "127.0.0.1"], "tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1:notaport"], "tcp://HOST:PORT"),
    (["--set", "mpc.horizon=1.0"], "grid"),
    (["--out", ""], "--out"),
    (["--max-memory", "1K"], "--max-memory"),
], ids=["trials 0", "workers 0", "dead scheduler", "no port", "bad port", "gridded key", "empty out", "memory"])
@pytest.mark.timeout(120)  # a dead scheduler once hung for 30 s, then printed a traceback
def test_a_bad_sweep_is_refused_in_one_line(argv, key, tmp_path, capsys):
    refused(["sweep", str(write_sweep(tmp_path)), "--out", str(tmp_path / "out"), *argv], capsys, key)
    assert not (tmp_path / "out").exists()


def test_a_sweep_run_again_with_other_settings_runs_new_trials(tmp_path):
    """The trial key is a digest of every validated setting: another --set is another trial."""
    from curvetrack.studies.sweep import _trial_paths, load_sweep

    path = write_sweep(tmp_path)
    same = [load_sweep(path), load_sweep(path)]
    other = load_sweep(path, overrides=["mpc.eta3=10.0"])
    out = tmp_path / "out"
    assert [_trial_paths(out, t) for t in same[0].trials] == [_trial_paths(out, t) for t in same[1].trials]
    assert not {_trial_paths(out, t)[0] for t in same[0].trials} & {_trial_paths(out, t)[0] for t in other.trials}
    assert len({t.digest for t in same[0].trials}) == len(same[0].trials)  # seeds differ: every trial its own


def test_a_value_that_becomes_non_finite_later_is_a_counted_fallback():
    """alpha = x^2 + y^2 - 4 + 1e-9 log(x + 1)^2 is nearly the circle of radius 2 but NaN for x < -1: robots
    start where it is finite and circulate into where it is not; they are held there, counted,
    and nothing non-finite reaches a state, W or metrics.json."""
    from curvetrack.experiments.runner import prepare_scenario, run_scenario
    from curvetrack.scenario.load import load_scenario

    settings = load_scenario(SMALL, ['curve.expr="x**2 + y**2 - 4 + 1e-9*log(x + 1)**2"', "robots.count=3",
                                     "robots.positions=[[1.5, -2.0], [2.5, 0.5], [0.5, 2.5]]", "duration=20.0",
                                     'mpc.solver="fast"'])
    result = run_scenario(settings, config=prepare_scenario(settings))
    assert result.metrics.field_fallbacks > 0
    assert np.all(np.isfinite(result.position)) and np.all(np.isfinite(result.W))
    assert isinstance(result.metrics.W_final, float) and np.isfinite(result.metrics.W_final)
    json.dumps(result.metrics.to_json(), allow_nan=False)


def test_a_ctrl_c_while_building_ends_the_run_at_once_and_writes_nothing(tmp_path):
    """The centralized problem over 40 robots takes seconds to build inside one native call that
    Python cannot interrupt; before the first step SIGINT keeps its default action."""
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "curvetrack.cli", "run", str(ROOT / "scenarios" /
                             "dmpc-centralized-si-exp.toml"), "--set", "robots.count=40", "--set",
                             "robots.start_box=[-20, 20, -20, 20]", "--set", 'mpc.solver="ipopt"', "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(2.5)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    started = time.perf_counter()
    proc.communicate(timeout=60)
    ended_after = time.perf_counter() - started
    assert proc.returncode in (-signal.SIGINT, 130)
    # SIGINT's default action while preparing: at once (an Ipopt build would take minutes); the
    # bound is generous so that a busy machine does not fail it
    assert ended_after < 30, f"SIGINT honoured only after {ended_after:.1f} s"
    assert not out.exists()


def test_starts_are_placed_like_the_quadratic_reference_and_a_count_that_cannot_fit_is_refused_at_once():
    from scipy.spatial import cKDTree

    from curvetrack.scenario.common import ScenarioError, packing_bound, sample_positions

    def reference(rng, count, box, separation, attempts=200):  # the earlier O(N^2) placement
        low, high = np.asarray(box[0::2], float), np.asarray(box[1::2], float)
        points, placed = np.empty((count, len(low))), 0
        for _ in range(attempts):
            for candidate in rng.uniform(low, high, size=(max(4 * (count - placed), 16), len(low))):
                if placed == 0 or np.min(np.sum((points[:placed] - candidate) ** 2, axis=1)) >= separation**2:
                    points[placed] = candidate
                    placed += 1
                    if placed == count:
                        return points
        raise AssertionError("not placed")

    for seed, count, box in [(0, 12, (-4, 4, -4, 6)), (5, 40, (-4, 4, -4, 6)), (2, 8, (-3, 3, -3, 3, 0, 2)),
                             (7, 30, (-3, 3, -3, 3, 1, 1))]:
        assert np.array_equal(sample_positions(np.random.default_rng(seed), count, box, 0.8),
                              reference(np.random.default_rng(seed), count, box, 0.8))
    many = sample_positions(np.random.default_rng(1), 5000, (-100, 100, -100, 100), 0.8)
    assert cKDTree(many).query_pairs(0.8 - 1e-12) == set()
    bound = packing_bound(100000, (-4, 4, -4, 6), 0.8)
    assert 100 < bound < 250
    with pytest.raises(ScenarioError, match="cannot fit"):
        sample_positions(np.random.default_rng(0), 100000, (-4, 4, -4, 6), 0.8)


def test_the_estimate_grows_with_what_drives_it():
    from curvetrack.experiments.kind import experiment_for
    from curvetrack.scenario.load import load_scenario

    def budget(path, *sets):
        settings = load_scenario(path, list(sets))
        return experiment_for(settings.kind).estimate(settings)

    small = budget(SMALL, 'mpc.solver="ipopt"')
    assert 2e8 < small.memory_bytes < 1e9 and 1 < small.seconds < 300  # Ipopt, 40 s: measured 61 s
    assert budget(SMALL, "duration=4000.0").memory_bytes > 2.5 * small.memory_bytes
    assert budget(SMALL, 'mpc.solver="fast"').seconds < small.seconds / 10
    central = budget(str(ROOT / "scenarios" / "dmpc-centralized-si-exp.toml"), "robots.count=100",
                     "robots.start_box=[-20, 20, -20, 20]")
    assert 0.7e9 < central.memory_bytes < 4e9  # measured: 1.5 GB peak
    quad = budget(FOUR)
    assert quad.memory_bytes < 1e9 and budget(FOUR, "duration=36000.0").memory_bytes > 5 * quad.memory_bytes


def test_threads_follow_the_cores_other_processes_leave_free(monkeypatch):
    """Idle: as many threads as asked; with two busy processes on the cores: one; the user's
    $CURVETRACK_THREADS is used as given."""
    from curvetrack import codegen
    from curvetrack.studies.contention import busy_processes

    monkeypatch.delenv("CURVETRACK_THREADS", raising=False)
    assert codegen.threads_for(1) == 1
    cores = codegen.FreeCores(interval=0.3, first=0.3)
    with busy_processes(cores.cores, limit_s=30):
        time.sleep(0.4)
        busy = cores.free()
    assert busy < 0.75, f"{busy:.2f} cores free with every core busy"
    monkeypatch.setenv("CURVETRACK_THREADS", "2")
    assert codegen.threads_for(2) == 2


def test_busy_processes_are_started_and_ended_by_pid():
    from curvetrack.studies.contention import busy_processes

    with busy_processes(2, limit_s=30) as pids:
        assert len(pids) == 2
        for pid in pids:
            os.kill(pid, 0)  # alive
    time.sleep(0.2)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


# -- random scenario edits ----------------------------------------------------------------------

def _schema_keys(model, prefix: str = "") -> list[str]:
    """Every dotted key of a settings model, tables entered."""
    from pydantic import BaseModel

    keys = []
    for name, info in model.model_fields.items():
        kind = info.annotation
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            keys += _schema_keys(kind, f"{prefix}{name}.")
        else:
            keys.append(f"{prefix}{name}")
    return keys


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if value != value else ("inf" if value == float("inf") else "-inf" if value == float("-inf")
                                             else repr(value))
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"


def _values():
    from hypothesis import strategies as st

    numbers = st.one_of(
        st.integers(-3, 3), st.integers(min_value=-2**63, max_value=2**63 - 1),
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from([0.0, -0.0, 1e-300, 1e-9, 0.05, 0.1, 0.3, 0.5, 1.0, 2.5, 40.0, 1e6, 1e9, 1e308, -1.0]),
    )
    texts = st.one_of(st.text(max_size=12), st.sampled_from(
        ["", "x", "x**2+y**2-4", "log(x)+y", "1/0", "sin(t)", "velocity", "fast", "ipopt", "auto", "set", "exponential",
         "centralized", "double", "euler", "mapped", "__import__('os')", "x" * 20000]))
    scalars = st.one_of(numbers, texts, st.booleans())
    return st.one_of(scalars, st.lists(scalars, max_size=7), st.lists(st.lists(numbers, max_size=4), max_size=5),
                     st.dictionaries(st.sampled_from(["axis", "shape", "amplitude", "end", "x", "a"]), scalars,
                                     max_size=3))


BASES = {"dmpc": (SMALL, ["duration=0.3", 'mpc.solver="fast"']), "cascade": (FOUR, ["duration=0.3"]),
         "tracking": (EIGHT, ["duration=0.3"])}


@pytest.mark.parametrize("kind", list(BASES))
def test_random_scenario_edits_run_or_are_refused_in_one_line(kind, tmp_path, capsys):
    """Random keys of the schema (and a few that are not), random values of every type and
    magnitude: each edit runs (exit 0) or is refused (exit 2, one line), never a traceback. (A
    run's estimated time is capped by --max-time; no wall-clock limit is asserted: the machine
    may be busy, and pytest-timeout ends a run that hangs.)"""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from curvetrack.scenario.settings import SCENARIOS

    path, short = BASES[kind]
    keys = _schema_keys(SCENARIOS[kind]) + ["nonsense", "robots.nonsense", "kind"]
    counter = iter(range(10**6))

    # CURVETRACK_FUZZ=N: N random (not the fixed) examples per kind, for a longer search by hand
    fuzz = int(os.environ.get("CURVETRACK_FUZZ", "0"))

    @settings(max_examples=fuzz or 60, deadline=None, derandomize=not fuzz,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(key=st.sampled_from(keys), value=_values())
    def check(key, value):
        out = tmp_path / f"run{next(counter)}"
        argv = ["run", path, *[a for s in short for a in ("--set", s)], "--set", f"{key}={_toml(value)}",
                "--no-plots", "--max-time", "4", "--out", str(out)]
        code, _, err = cli(argv, capsys)
        lines = [line for line in err.strip().splitlines() if not line.startswith(("curvetrack: running",
                                                                                     "curvetrack: warning"))]
        assert code in (0, 2), (key, value, err)
        if code == 2:
            assert len(lines) == 1 and lines[0].startswith("curvetrack: error: "), (key, value, err)
            assert not out.exists()
        else:
            assert lines == [], (key, value, err)
            metrics = json.loads((out / "metrics.json").read_text())  # strict JSON, whole
            # a run ends at its duration, or earlier with the reason recorded (a vehicle diverged)
            assert metrics["duration"] > 0 or metrics.get("diverged_at_s") is not None, metrics

    check()


def test_a_cascade_field_that_becomes_non_finite_is_counted_and_w_stays_finite():
    """The cascade's version: alpha1 undefined for x < -1 on the vehicles' way round the curve;
    a vehicle there hovers (its command was not finite), counted in field_fallbacks, and W
    leaves out what it cannot evaluate (W_excluded_final) instead of becoming NaN."""
    from curvetrack.experiments.runner import prepare_scenario, run_scenario
    from curvetrack.scenario.load import load_scenario

    settings = load_scenario(FOUR, ['curve.alpha1="x**2 + y**2 - 4 + 1e-9*log(x + 1)**2"', "duration=40.0",
                                    "robots.positions=[[2.5, 0.5, 1.0], [0.5, 2.5, 0.5], [0.5, -2.5, 1.5], [2.0, -1.5, 0.5]]"])
    result = run_scenario(settings, config=prepare_scenario(settings))
    metrics = result.metrics
    assert metrics.field_fallbacks > 0
    assert np.all(np.isfinite(result.arrays["W"])) and np.isfinite(metrics.W_final)
    assert metrics.W_excluded_final >= 0
    json.dumps(metrics.to_json(), allow_nan=False)
