"""Every refusal of the command line, compared with what it said before a change: a corpus of
bad inputs (scenario keys, options, files, directories) each answered with one line and exit
status 2, nothing written. ``tests/data/refusals.json`` holds the recorded answers; a change
that alters one of them shows here (record anew, deliberately, with
``CURVETRACK_RECORD_REFUSALS=1 pytest tests/test_refusals.py``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RECORD = ROOT / "tests" / "data" / "refusals.json"

STAR, SMALL = "scenarios/dmpc-star.toml", "scenarios/dmpc-distributed-small.toml"
QUAD, EIGHT = "scenarios/quad-4.toml", "scenarios/quad-figure-eight.toml"
OBST = "scenarios/dmpc-obstacles.toml"
UNI = "scenarios/dmpc-unicycles.toml"


def _run(scenario: str, *sets: str, extra: tuple[str, ...] = ()) -> list[str]:
    return ["run", scenario, *[item for value in sets for item in ("--set", value)], "--out", "out", *extra]


# (name, argv): every one must be refused in one line, exit 2, nothing written under out/.
CASES = [
    ("radius negative", _run(STAR, "robots.radius=-1")),
    ("expression import", _run(STAR, 'curve.expr="__import__(x)"')),
    ("alpha undefined at a start", _run(STAR, 'curve.expr="log(x) + y"')),
    ("memory", _run(STAR, "duration=1e6", extra=("--max-memory", "8G"))),
    ("duration overflow", _run(SMALL, "duration=1e308")),
    ("duration under a cycle", _run(SMALL, "duration=1e-300")),
    ("duration not whole cycles", _run(SMALL, "duration=0.15")),
    ("horizon huge", _run(SMALL, "mpc.horizon=1e6")),
    ("horizon of 1000 steps", _run(SMALL, "mpc.horizon=100")),
    ("horizon not whole steps", _run(SMALL, "mpc.horizon=0.35")),
    ("no robot", _run(SMALL, "robots.count=0")),
    ("too many robots", _run(SMALL, "robots.count=100001")),
    ("100 000 robots", _run(SMALL, "robots.count=100000", extra=("--max-memory", "8G"))),
    ("alpha imaginary", _run(SMALL, 'curve.expr="sqrt(-1)+x"')),
    ("alpha overflowing", _run(SMALL, 'curve.expr="x**9**9**9"')),
    ("alpha division by zero", _run(SMALL, 'curve.expr="1/0"')),
    ("no zero set", _run(SMALL, 'curve.expr="x**2+y**2+1"')),
    ("constant", _run(SMALL, 'curve.expr="0"')),
    ("expression syntax", _run(SMALL, 'curve.expr="x+"')),
    ("expr and name", _run(SMALL, 'curve.name="star"')),
    ("unknown curve name", _run(SMALL, 'curve={name = "nope"}')),
    ("positions of 1e308", _run(SMALL, "robots.count=2", "robots.positions=[[1e308, 0], [0, 0]]")),
    ("identical starts", _run(SMALL, "robots.count=2", "robots.positions=[[1, 1], [1, 1]]")),
    ("starts in contact", _run(SMALL, "robots.count=2", "robots.positions=[[0, 0], [0, 0.1]]")),
    ("positions count", _run(SMALL, "robots.positions=[[0, 0], [0, 3]]")),
    ("min_separation below contact", _run(SMALL, "robots.min_separation=0.1")),
    ("theta_d beyond theta_max", _run(SMALL, "mpc.theta_d=[5, 0.5]")),
    ("range below radius", _run(SMALL, "robots.range=0.1")),
    ("zeta of 1e308", _run(SMALL, "mpc.zeta=1e308")),
    ("zeta overflowing the repulsion", _run(SMALL, "mpc.zeta=1e4")),
    ("unknown mode", _run(SMALL, 'mpc.mode="bogus"')),
    ("unknown avoidance", _run(SMALL, 'mpc.avoidance="bogus"')),
    ("unknown solver", _run(SMALL, 'mpc.solver="bogus"')),
    ("unknown dynamics", _run(SMALL, 'robots.dynamics="triple"')),
    ("unknown key", _run(SMALL, "mpc.bogus=1")),
    ("unknown table", _run(SMALL, "bogus.x=1")),
    ("count as a string", _run(SMALL, 'robots.count="12"')),
    ("baseline without mode none", _run(SMALL, "baseline.theta=[0.2, 0.2]")),
    ("baseline beyond theta_max", _run(SMALL, 'mpc.mode="none"', "baseline.theta=[5, 0]")),
    ("network with mode none", _run(SMALL, 'mpc.mode="none"', "network.loss=0.1")),
    ("fault with the centralized mode", _run(SMALL, 'mpc.mode="centralized"',
                                               'fault=[{robot = 1, at = 1.0, kind = "crash"}]')),
    ("fault of a robot that does not exist", _run(SMALL, 'fault=[{robot = 99, at = 1.0, kind = "crash"}]')),
    ("fault after the run", _run(SMALL, 'fault=[{robot = 1, at = 1000.0, kind = "crash"}]')),
    ("unknown fault kind", _run(SMALL, 'fault=[{robot = 1, at = 1.0, kind = "bogus"}]')),
    ("loss beyond one", _run(SMALL, "network.loss=1.5")),
    ("timeout zero", _run(SMALL, "network.timeout=0")),
    ("orca with double integrators", _run(SMALL, 'safety.filter="orca"', 'robots.dynamics="double"')),
    ("safety margin past the range", _run(SMALL, 'safety.filter="cbf"', "safety.margin=5")),
    ("orca time horizon zero", _run(SMALL, 'safety.filter="orca"', "safety.time_horizon=0")),
    ("unknown filter", _run(SMALL, 'safety.filter="bogus"')),
    ("sensing range zero", _run(SMALL, 'safety.filter="cbf"', "safety.sensing_range=0")),
    ("sensing range negative", _run(SMALL, 'safety.filter="cbf"', "safety.sensing_range=-1")),
    ("sensing range beyond 1e9", _run(SMALL, 'safety.filter="cbf"', "safety.sensing_range=2e9")),
    ("sensing range inside the margin", _run(SMALL, 'safety.filter="cbf"', "safety.sensing_range=0.6")),
    ("stopping barrier with no speed left", _run(SMALL, 'robots.dynamics="double"', 'safety.filter="cbf"',
                                                  "simulation.substeps=1", "safety.max_acceleration=300")),
    ("noise too loud", _run(SMALL, "noise.power_db=100")),
    ("no substep", _run(SMALL, "simulation.substeps=0")),
    ("negative scale", _run(SMALL, "scale.length=-1")),
    ("negative seed", _run(SMALL, "seed=-1")),
    ("seed past 1e9", _run(SMALL, "seed=99999999999999999999")),
    ("network seed past 1e9", _run(SMALL, "network.seed=1000000001")),
    ("name with terminal escapes", _run(SMALL, 'name="\\u001b]0;pwned\\u0007\\u001b[31mred\\nall 0 collisions"')),
    ("name of 10 001 characters", _run(SMALL, 'name="' + "n" * 10001 + '"')),
    ("two faults on one robot", _run(SMALL, 'fault=[{robot = 3, at = 1.0, kind = "crash"}, '
                                             '{robot = 3, at = 0.5, kind = "stuck"}]')),
    ("set without a value", ["run", SMALL, "--set", "duration", "--out", "out"]),
    ("set with bad TOML", ["run", SMALL, "--set", "robots.start_box=[1", "--out", "out"]),
    ("set into a value", _run(SMALL, "duration.x=1")),
    ("no such scenario", _run("scenarios/nope.toml")),
    ("unknown kind", _run(SMALL, 'kind="bogus"')),
    ("malformed memory limit", _run(SMALL, extra=("--max-memory", "lots"))),
    ("memory limit too small", _run(SMALL, extra=("--max-memory", "1M"))),
    ("time limit zero", _run(SMALL, extra=("--max-time", "0"))),
    ("time limit too short", _run(SMALL, 'mpc.solver="ipopt"', extra=("--max-time", "0.001"))),
    ("unknown option", _run(SMALL, extra=("--bogus",))),
    ("empty output directory", ["run", SMALL, "--out", ""]),
    ("output is a device", ["run", SMALL, "--out", "/dev/null"]),
    ("quadrotor starts in contact", _run(QUAD, "robots.positions=[[0, 0, 1], [0, 0.2, 1], [3, 0, 1], [0, 3, 1]]")),
    ("cascade surface undefined at a start", _run(QUAD, 'curve.alpha1="log(x)+y"')),
    ("cascade curve empty", _run(QUAD, 'curve.alpha1="x**2+y**2+4"')),
    ("cascade expression syntax", _run(QUAD, 'curve.alpha1="x+"')),
    ("cascade alpha1 with z", _run(QUAD, 'curve.alpha1="x + z"')),
    ("orca in the cascade", _run(QUAD, 'safety.filter="orca"')),
    ("negative gain", _run(QUAD, "controller.k1=[-1.0, 2.0, 4.5]")),
    ("plant rate not a multiple", _run(QUAD, "simulation.plant_rate=999")),
    ("cascade count against positions", _run(QUAD, "robots.count=5")),
    ("reference syntax", _run(EIGHT, 'reference.x="t+"')),
    ("tracking unknown key", _run(EIGHT, "vehicle.bogus=1")),
    ("sweep grid key", ["sweep", "sweeps/fig5-12.toml", "--set", "mpc.horizon=0.5", "--out", "out"]),
    ("sweep scheduler closed", ["sweep", "sweeps/fig5-12.toml", "--scheduler", "tcp://127.0.0.1:1", "--out", "out"]),
    ("sweep scheduler malformed", ["sweep", "sweeps/fig5-12.toml", "--scheduler", "nowhere", "--out", "out"]),
    ("sweep file missing", ["sweep", "sweeps/nope.toml", "--out", "out"]),
    ("sweep bad trials", ["sweep", "sweeps/fig5-12.toml", "--trials", "0", "--out", "out"]),
    ("swarm of the centralized mode", ["swarm", SMALL, "--set", 'mpc.mode="centralized"', "--out", "out"]),
    ("swarm of quadrotors", ["swarm", QUAD, "--out", "out"]),
    ("swarm filter in nowhere", ["swarm", SMALL, "--filter-in", "nowhere", "--out", "out"]),
    ("world endpoint", ["world", SMALL, "--listen", "garbage", "--out", "out"]),
    ("agent endpoint", ["agent", SMALL, "--robot", "0", "--connect", "garbage"]),
    ("agent robot", ["agent", SMALL, "--robot", "99", "--connect", "tcp/127.0.0.1:1", "--wait", "0.1"]),
    ("report of nothing", ["report", "nowhere"]),
    ("plot of nothing", ["plot", "nowhere"]),
    ("animate of nothing", ["animate", "nowhere"]),
    ("animate colour", ["animate", "nowhere", "--colour", "bogus"]),
    ("example rho", ["example", "admm", "--rho", "0", "--out", "out"]),
    ("unknown command", ["bogus"]),
    # a swarm agent's endpoint on an address that is not this machine's (a name that cannot
    # resolve: test_swarm.py, the resolver's own words vary)
    ("agent listening on another machine", ["agent", SMALL, "--robot", "0", "--connect", "tcp/127.0.0.1:7447",
                                            "--listen", "tcp/8.8.8.8:5000", "--wait", "2"]),
    # unicycles (docs/explanation/unicycles.md)
    ("unicycle turn rate zero", _run(UNI, "robots.max_turn_rate=0")),
    ("unicycle speed negative", _run(UNI, "robots.max_speed=-1")),
    ("unicycle min_speed at max_speed", _run(UNI, "robots.min_speed=1.0")),
    ("unicycle min_speed negative", _run(UNI, "robots.min_speed=-0.1")),
    ("unicycle with ORCA", _run(UNI, 'safety.filter="orca"')),
    ("unicycle filter beyond range", _run(UNI, "robots.look_ahead=0.5")),
    ("unicycle headings count", _run(UNI, "robots.headings=[0.0, 1.0]")),
    # obstacles (docs/explanation/obstacles.md)
    ("robot starting inside an obstacle", _run(OBST, "robots.count=2", "robots.positions=[[1.2, 0.1], [-3, -3]]")),
    ("robot touching an obstacle", _run(OBST, "robots.count=2", "robots.positions=[[1.8, 0.0], [-3, -3]]")),
    ("polygon not convex", _run(OBST, 'obstacle=[{shape = "polygon", vertices = [[0, 0], [2, 2], [2, 0], [0, 2]]}]')),
    ("polygon intersecting itself", _run(OBST, 'obstacle=[{shape = "polygon", vertices = [[3, 0], [-2.43, 1.76], '
                                                '[0.93, -2.85], [0.93, 2.85], [-2.43, -1.76]]}]')),
    ("polygon of two vertices", _run(OBST, 'obstacle=[{shape = "polygon", vertices = [[0, 0], [1, 0]]}]')),
    ("obstacle radius zero", _run(OBST, 'obstacle=[{shape = "circle", center = [3, 3], radius = 0}]')),
    ("obstacle radius negative", _run(OBST, 'obstacle=[{shape = "circle", center = [3, 3], radius = -1}]')),
    ("obstacle path not finite at 0", _run(OBST, 'obstacle=[{shape = "circle", radius = 0.3, path = ["1/t", "0"]}]')),
    ("obstacle path refused", _run(OBST, 'obstacle=[{shape = "circle", radius = 0.3, path = ["__import__(t)", "0"]}]')),
    ("obstacle unknown shape", _run(OBST, 'obstacle=[{shape = "hexagon", center = [3, 3], radius = 1}]')),
    ("obstacle 3-D in the plane", _run(OBST, 'obstacle=[{shape = "sphere", center = [3, 3, 0], radius = 1}]')),
    ("obstacle planar in 3-D", _run(QUAD, 'obstacle=[{shape = "circle", center = [3, 3], radius = 1}]')),
    ("obstacle key of another shape", _run(OBST, 'obstacle=[{shape = "circle", center = [3, 3], radius = 1, '
                                                  'size = [1, 1, 1]}]')),
    ("obstacles mode unknown", _run(OBST, 'mpc.obstacles="bogus"')),
    ("staleness zero", _run(SMALL, "mpc.staleness=0")),
    ("async centralized", _run(SMALL, 'mpc.synchrony="async"', 'mpc.mode="centralized"')),
    ("synchrony unknown", _run(SMALL, 'mpc.synchrony="sometimes"')),
    ("slow factor one", _run(SMALL, 'fault=[{robot = 0, at = 1.0, kind = "slow", factor = 1.0}]')),
    ("slow factor missing", _run(SMALL, 'fault=[{robot = 0, at = 1.0, kind = "slow"}]')),
    ("factor on a crash", _run(SMALL, 'fault=[{robot = 0, at = 1.0, kind = "crash", factor = 2.0}]')),
    ("swarm too many agents", ["swarm", SMALL, "--set", "robots.count=200", "--set",
                               "robots.start_box=[-40.0, 40.0, -40.0, 40.0]", "--max-agents", "64", "--out", "out"]),
    ("orca with a moving obstacle", _run(OBST, 'safety.filter="orca"', 'obstacle=[{shape = "circle", radius = 0.3, '
                                                                      'path = ["3 + t", "3"]}]')),
]


def _answer(run_main, argv: list[str]) -> dict:
    code, _, err = run_main(argv)
    return {"code": code, "stderr": err}


@pytest.fixture
def workspace(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in ("scenarios", "sweeps"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def test_the_corpus_is_large_and_named_once():
    names = [name for name, _ in CASES]
    assert len(names) >= 50 and len(set(names)) == len(names)


@pytest.mark.skipif(not os.environ.get("CURVETRACK_RECORD_REFUSALS"), reason="records the answers when asked")
def test_record(workspace, run_main):
    answers = {name: _answer(run_main, argv) for name, argv in CASES}
    RECORD.parent.mkdir(parents=True, exist_ok=True)
    RECORD.write_text(json.dumps(answers, indent=1, ensure_ascii=False) + "\n", encoding="utf-8")


@pytest.mark.parametrize("name, argv", CASES, ids=[name for name, _ in CASES])
def test_every_refusal_is_the_same_one_line(name, argv, workspace, run_main):
    recorded = json.loads(RECORD.read_text(encoding="utf-8"))[name]
    answer = _answer(run_main, argv)
    lines = answer["stderr"].strip().splitlines()
    assert answer["code"] == 2 and len(lines) == 1 and lines[0].startswith("curvetrack: error: "), answer
    assert answer == recorded
    assert not (workspace / "out").exists()
