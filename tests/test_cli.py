"""The command line: outputs users' scripts rely on, and one-line refusals with exit status 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from curvetrack.cli import app
from curvetrack.curves.library import NAMED_CURVES
from curvetrack.scenario import load_scenario
from curvetrack.scenario.settings import DmpcScenario

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "scenarios").glob("dmpc-*.toml"))
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")

METRIC_KEYS = {"collisions", "min_pair_distance", "W_final", "duration", "wall_time_s", "solves", "solver_failures",
               "solve_time_ms"}


def test_every_dissertation_scenario_is_there():
    names = {p.name for p in SCENARIOS}
    assert names >= {
        "dmpc-centralized-si-exp.toml", "dmpc-centralized-si-set.toml", "dmpc-centralized-di-exp.toml",
        "dmpc-centralized-di-set.toml", "dmpc-distributed-small.toml", "dmpc-distributed-big.toml",
        "dmpc-distributed-20.toml", "dmpc-noise.toml", "dmpc-star.toml",
    }


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_every_scenario_runs_a_few_cycles_headless(path, tmp_path):
    out = tmp_path / "out"
    result = runner.invoke(app, ["run", str(path), "--out", str(out), "--set", "duration=0.3"])
    assert result.exit_code == 0, result.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert METRIC_KEYS <= set(metrics)
    assert set(metrics["solve_time_ms"]) >= {"median", "p95", "max"}
    assert metrics["duration"] == 0.3 and metrics["solver_failures"] == 0
    with np.load(out / "trajectory.npz") as data:
        scenario = load_scenario(path)
        assert data["t"].shape == (4,)
        assert data["position"].shape == (4, scenario.robots.count, 2)
    for figure in ("trajectories.png", "W.png", "solve_time.png"):
        assert (out / figure).stat().st_size > 1000


def test_demo_is_the_distributed_small_scenario():
    """The demo runs the shipped file; the file is Sec. 5.2's defaults on the small curve, with
    the default solver "auto" ("fast" where a C compiler is present)."""
    from_file = load_scenario(SMALL)
    defaults = DmpcScenario.model_validate({"kind": "dmpc", "name": "demo", "seed": 1, "duration": 40.0,
                                            "curve": {"expr": NAMED_CURVES["quartic-small"]}})
    assert from_file.mpc.solver == "auto"
    exclude = {"name": True, "description": True}
    assert defaults.model_dump(exclude=exclude) == from_file.model_dump(exclude=exclude)


def test_set_overrides_reach_the_run(tmp_path):
    out = tmp_path / "o"
    result = runner.invoke(app, ["run", SMALL, "--out", str(out), "--no-plots", "--set", "robots.count=6",
                                 "--set", 'curve.expr="x**2 + y**2 - 4"', "--set", "robots.start_box=[-4.0, 4.0, -4.0, 6.0]",
                                 "--set", "duration=0.2", "--set", "mpc.avoidance=set"])
    assert result.exit_code == 0, result.output
    scenario = json.loads((out / "scenario.json").read_text())
    assert scenario["robots"]["count"] == 6 and scenario["curve"]["expr"] == "x**2 + y**2 - 4"
    assert scenario["mpc"]["avoidance"] == "set"
    assert not (out / "trajectories.png").exists()


BAD = [
    (["--set", "robots.speed=1"], "robots.speed: unknown key"),
    (["--set", "robots.count=\"12\""], "robots.count: input should be a valid integer"),
    (["--set", "robots.count=2.5"], "robots.count:"),
    (["--set", "robots.radius=-0.3"], "robots.radius: input should be greater than 0"),
    (["--set", "robots.range=0"], "robots.range: input should be greater than 0"),
    (["--set", "robots.count=0"], "robots.count: input should be greater than 0"),
    (["--set", "mpc.horizon=0.35"], "mpc.horizon: 0.35 s is not a whole number"),
    (["--set", "mpc.avoidance=\"soft\""], "mpc.avoidance: unknown value 'soft'"),
    (["--set", "mpc.mode=\"central\""], "mpc.mode: unknown value 'central'"),
    (["--set", "robots.dynamics=\"triple\""], "robots.dynamics: unknown value 'triple'"),
    (["--set", "curve.expr=\"x**2 +\""], "curve.expr: refused end of expression at column 7"),
    (["--set", "curve.expr=\"__import__(x)\""], "curve.expr: refused '__import__'"),
    (["--set", "curve.expr=\"os.system(1)\""], "curve.expr: refused '.'"),
    (["--set", "robots.start_box=[1.0, 0.0, 0.0, 1.0]"], "robots.start_box: must be"),
    (["--set", "noise.power_db=\"loud\""], "noise.power_db: input should be a valid number"),
    (["--set", "kind=\"lunar\""], "kind: unknown value 'lunar'"),
    (["--set", "robots.count=12 13"], "--set robots.count:"),
    (["--set", "justakey"], "--set justakey: expected KEY=VALUE"),
]


@pytest.mark.parametrize("extra, expected", BAD, ids=[b[1].split(":")[0] + str(i) for i, b in enumerate(BAD)])
def test_invalid_input_exits_2_with_one_line_and_writes_nothing(extra, expected, tmp_path):
    out = tmp_path / "never"
    result = runner.invoke(app, ["run", SMALL, "--out", str(out), *extra])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], lines
    assert "Traceback" not in result.output
    assert not out.exists()


def test_malformed_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('kind = "dmpc"\n[curve\nexpr = 1\n')
    result = runner.invoke(app, ["run", str(bad), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "not valid TOML" in result.stderr
    missing = runner.invoke(app, ["run", str(tmp_path / "nope.toml")])
    assert missing.exit_code == 2 and "no such file" in missing.stderr
    nocurve = tmp_path / "nocurve.toml"
    nocurve.write_text('kind = "dmpc"\n')
    result = runner.invoke(app, ["run", str(nocurve), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "curve: required key is missing" in result.stderr
    assert not (tmp_path / "o").exists()


def test_real_process_exit_status_and_stderr(tmp_path):
    """The installed entry point, as a user's shell sees it."""
    proc = subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", SMALL, "--set", "robots.radius=-1",
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == "curvetrack: error: robots.radius: input should be greater than 0 (got -1)"
    assert proc.stdout == ""


def test_example_admm_json(tmp_path):
    result = runner.invoke(app, ["example", "admm", "--rho", "5", "--iterations", "40", "--json", "--out", str(tmp_path)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["rho"] == 5 and data["iterations"] == 40
    assert np.allclose(data["z"], [3.4, 3.2], atol=1e-2)
    assert len(data["x"]) == 3 and len(data["y"]) == 3
    assert (tmp_path / "admm-rho5.png").exists()


def test_help_lists_the_commands():
    result = runner.invoke(app, ["--help"])
    for command in ("run", "demo", "sweep", "example"):
        assert command in result.output


def test_ctrl_c_saves_the_finished_cycles(tmp_path):
    """Ipopt swallows SIGINT inside a solve; the CLI's handler stops after the current cycle."""
    import os
    import signal
    import time

    out = tmp_path / "o"
    proc = subprocess.Popen([sys.executable, "-m", "curvetrack.cli", "run", SMALL, "--out", str(out), "--set",
                             'mpc.solver="ipopt"'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    assert "curvetrack: running" in proc.stderr.readline()  # the first cycle is done, the handler installed
    time.sleep(3)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted at t =" in err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and 0 < metrics["duration"] < 40
    with np.load(out / "trajectory.npz") as data:
        assert data["position"].shape[0] == round(metrics["duration"] / 0.1) + 1
    assert metrics["solver_failures"] == 0


def test_plot_redraws_a_saved_run(tmp_path):
    out = tmp_path / "o"
    assert runner.invoke(app, ["run", SMALL, "--out", str(out), "--no-plots", "--set", "duration=0.2"]).exit_code == 0
    assert not (out / "W.png").exists()
    result = runner.invoke(app, ["plot", str(out)])
    assert result.exit_code == 0, result.output
    assert (out / "W.png").exists() and (out / "trajectories.png").exists()
    assert runner.invoke(app, ["plot", str(tmp_path / "nothing")]).exit_code == 2
