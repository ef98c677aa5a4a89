"""Every limit of docs/reference/limits.md's table, at the limit and one past it.

The test reads the table: each row's first cell must have a case here (a row added to the docs
without one fails, and so does a case whose row was removed). A case is a scenario, the
overrides that sit at the limit (accepted), and those one past it (refused, the message naming
the key). "One past" is the next representable step where the limit is a number (1e9 and
1000000001, 10 000 characters and 10 001)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from curvetrack.params import ScenarioError
from curvetrack.scenario.load import load_scenario

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "docs" / "reference" / "limits.md"
SMALL, QUAD = "scenarios/dmpc-distributed-small.toml", "scenarios/quad-4.toml"
UNI, OBST = "scenarios/dmpc-unicycles.toml", "scenarios/dmpc-obstacles.toml"
PAD = "x**2 + y**2 - 1"  # a curve's expression, padded with spaces to a length
TWO = ("robots.count=2", "robots.positions=[[0.0, 0.0], [3.0, 0.0]]")


def rows() -> list[str]:
    """The first cells of the "Values" table, without their backticks."""
    text = TABLE.read_text(encoding="utf-8").split("## Values", 1)[1].split("\n## ", 1)[0]
    cells = [line.split("|")[1].strip() for line in text.splitlines() if line.startswith("| ")]
    return [cell.replace("`", "") for cell in cells[1:] if not set(cell) <= {"-"}]  # without the header


def expression(length: int) -> str:
    return '"' + PAD + " " * (length - len(PAD)) + '"'


# row -> [(scenario, accepted overrides, refused overrides, a word of the refusal)]; several per row
CASES: dict[str, list[tuple]] = {
    "every number of a scenario": [
        (SMALL, ["mpc.eta3=1e9"], ["mpc.eta3=1.000000001e9"], "mpc.eta3"),
        (SMALL, ["robots.start_box=[-1e9, -999999990.0, -4.0, 6.0]"],
         ["robots.start_box=[-1.000000001e9, -999999990.0, -4.0, 6.0]"], "robots.start_box"),
    ],
    "every positive number": [(SMALL, ["mpc.rho=1e-12"], ["mpc.rho=9.99e-13"], "mpc.rho")],
    "robots.radius": [(SMALL, ["robots.radius=1e-6"], ["robots.radius=9.99e-7"], "robots.radius")],
    "duration": [(SMALL, ["duration=0.1"], ["duration=0.09"], "duration")],
    "mpc.horizon": [(SMALL, ["mpc.horizon=10.0"], ["mpc.horizon=10.1"], "mpc.horizon")],
    # eps_e = 4 r^2 = 0.36: zeta eps_e = 300 at zeta = 833.33...
    "mpc.zeta × eps_e (form 4.23)": [(SMALL, ["mpc.zeta=833.3"], ["mpc.zeta=833.4"], "mpc.zeta")],
    "mpc.theta_d": [(SMALL, ["mpc.theta_d=[1.0, -1.0]", "mpc.theta_max=1.0"],
                     ["mpc.theta_d=[1.0001, -1.0]", "mpc.theta_max=1.0"], "theta_d")],
    "robots.range (planar)": [(SMALL, ["robots.range=0.6001"], ["robots.range=0.6"], "robots.range")],
    "robots.positions": [(SMALL, ["robots.count=2", "robots.positions=[[0.0, 0.0], [0.6, 0.0]]"],
                          ["robots.count=2", "robots.positions=[[0.0, 0.0], [0.5999, 0.0]]"], "robots.positions")],
    "robots.min_separation": [(SMALL, ["robots.min_separation=0.6"], ["robots.min_separation=0.5999"],
                               "robots.min_separation")],
    "robots.count in a start_box": "packing",  # the sampler's own rule: test_the_packing_bound below
    "text (expressions, names, descriptions)": [
        (SMALL, [f"curve.expr={expression(10000)}"], [f"curve.expr={expression(10001)}"], "curve.expr"),
        (SMALL, ['name="' + "n" * 10000 + '"'], ['name="' + "n" * 10001 + '"'], "name"),
        (SMALL, ['description="' + "d" * 10000 + '"'], ['description="' + "d" * 10001 + '"'], "description"),
        (SMALL, ['description="two\\nlines\\tand a tab"'], ['description="a \\u001b[31m red one"'], "description"),
        (SMALL, ['name="one line"'], ['name="fake\\nall 0 collisions"'], "name"),
        (SMALL, ['name="plain"'], ['name="\\u001b]0;title\\u0007"'], "name"),
        (SMALL, ['name="plain"'], ['name="abc\\u202edcba"'], "name"),
    ],
    "seed, network.seed (and a sweep's seeds)": [
        (SMALL, ["seed=1000000000"], ["seed=1000000001"], "seed"),
        (SMALL, ["seed=0"], ["seed=-1"], "seed"),
        (SMALL, ["network.seed=1000000000"], ["network.seed=1000000001"], "network.seed"),
        (SMALL, ["seed=0"], ["seed=99999999999999999999"], "seed"),
    ],
    "network.loss": [(SMALL, ["network.loss=1.0"], ["network.loss=1.0001"], "network.loss"),
                     (SMALL, ["network.loss=0.0"], ["network.loss=-0.0001"], "network.loss")],
    "network.timeout": [(SMALL, ["network.timeout=1000"], ["network.timeout=1001"], "network.timeout"),
                        (SMALL, ["network.timeout=1"], ["network.timeout=0"], "network.timeout")],
    "[[fault]] robot, at": [
        (SMALL, ['fault=[{robot = 11, at = 39.9, kind = "crash"}]'], ['fault=[{robot = 12, at = 1.0, kind = "crash"}]'],
         "fault.robot"),
        (SMALL, ['fault=[{robot = 0, at = 39.9, kind = "crash"}]'], ['fault=[{robot = 0, at = 40.0, kind = "crash"}]'],
         "fault.at"),
    ],
    "[[fault]] per robot": [
        (SMALL, ['fault=[{robot = 3, at = 1.0, kind = "crash"}, {robot = 4, at = 0.5, kind = "stuck"}]'],
         ['fault=[{robot = 3, at = 1.0, kind = "crash"}, {robot = 3, at = 0.5, kind = "stuck"}, '
          '{robot = 3, at = 0.2, kind = "silent"}]'], "fault.robot"),
    ],
    "[network] (lossy) and [[fault]]": [
        (SMALL, ["network.loss=0.1"], ["network.loss=0.1", 'mpc.mode="centralized"'], "network"),
        (SMALL, ['fault=[{robot = 0, at = 1.0, kind = "crash"}]'],
         ['fault=[{robot = 0, at = 1.0, kind = "crash"}]', 'mpc.mode="none"'], "network"),
    ],
    'mpc.synchrony = "async"': [
        (SMALL, ['mpc.synchrony="async"', "mpc.staleness=1000"], ['mpc.synchrony="async"', "mpc.staleness=1001"],
         "mpc.staleness"),
        (SMALL, ['mpc.synchrony="async"', "mpc.staleness=1"], ['mpc.synchrony="async"', "mpc.staleness=0"],
         "mpc.staleness"),
        (SMALL, ['mpc.synchrony="async"'], ['mpc.synchrony="async"', 'mpc.mode="centralized"'], "mpc.synchrony"),
    ],
    "[[fault]] factor": [
        (SMALL, ['fault=[{robot = 0, at = 1.0, kind = "slow", factor = 1000.0}]'],
         ['fault=[{robot = 0, at = 1.0, kind = "slow", factor = 1000.1}]'], "factor"),
        (SMALL, ['fault=[{robot = 0, at = 1.0, kind = "slow", factor = 1.0001}]'],
         ['fault=[{robot = 0, at = 1.0, kind = "slow", factor = 1.0}]'], "factor"),
        (SMALL, ['fault=[{robot = 0, at = 1.0, kind = "crash"}]'],
         ['fault=[{robot = 0, at = 1.0, kind = "crash", factor = 2.0}]'], "factor"),
    ],
    "curvetrack swarm": "swarm",  # not a scenario key: test_the_swarm_size below
    "[[obstacle]]": [
        (SMALL, ["obstacle=[" + ", ".join(['{shape = "circle", center = [%d.0, 40.0], radius = 0.5}' % k
                                           for k in range(64)]) + "]"],
         ["obstacle=[" + ", ".join(['{shape = "circle", center = [%d.0, 40.0], radius = 0.5}' % k
                                    for k in range(65)]) + "]"], "obstacle"),
        (SMALL, ['obstacle=[{shape = "polygon", vertices = [[20.0, 20.0], [21.0, 20.0], [20.0, 21.0]]}]'],
         ['obstacle=[{shape = "polygon", vertices = [[20.0, 20.0], [21.0, 20.0]]}]'], "obstacle"),
        (SMALL, ['obstacle=[{shape = "circle", center = [20.0, 20.0], radius = 1e-12}]'],
         ['obstacle=[{shape = "circle", center = [20.0, 20.0], radius = 0.0}]'], "obstacle"),
        (SMALL, ['obstacle=[{shape = "circle", center = [20.0, 20.0], radius = 1.0}]'],
         ['obstacle=[{shape = "sphere", center = [20.0, 20.0, 0.0], radius = 1.0}]'], "obstacle.shape"),
        (SMALL, [*TWO, 'obstacle=[{shape = "circle", center = [0.0, 1.3], radius = 1.0}]'],
         [*TWO, 'obstacle=[{shape = "circle", center = [0.0, 1.29], radius = 1.0}]'], "robots.positions"),
    ],
    'safety.filter = "orca" with obstacles': [
        (SMALL, ['safety.filter="orca"', 'obstacle=[{shape = "circle", center = [20.0, 20.0], radius = 1.0}]'],
         ['safety.filter="orca"', 'obstacle=[{shape = "circle", center = [20.0, 20.0], radius = 1.0, '
                                  'velocity = [0.1, 0.0]}]'], "safety.filter"),
    ],
    "unicycles": [
        (UNI, ["robots.min_speed=0.999"], ["robots.min_speed=1.0"], "min_speed"),
        (UNI, ["robots.look_ahead=1e-12"], ["robots.look_ahead=0.0"], "look_ahead"),
        (UNI, ["robots.max_turn_rate=1e-12"], ["robots.max_turn_rate=0.0"], "max_turn_rate"),
        # 2 (0.3 + 0.05) + 0.05 = 0.75 < range
        (UNI, ["robots.range=0.7501"], ["robots.range=0.75"], "safety.margin"),
        (UNI, ['safety.filter="cbf"'], ['safety.filter="orca"'], "safety.filter"),
    ],
    # checked when the run is built (at the resolved starts), before anything runs
    "a curve (curve.expr, curve.alpha1)": [
        (SMALL, ['curve.expr="x + 0*y"'], ['curve.expr="0*x + 1"'], "curve", "built"),
        (SMALL, ['curve.expr="log(x + 100) + y"'], ['curve.expr="log(x) + y"'], "curve", "built"),
        (SMALL, ['curve.expr="x**2 + y**2 - 1"'], ['curve.expr="x**2 + y**2 + 1"'], "curve", "built"),
        (QUAD, ['curve.alpha1="x**2 + y**2 - 4"'], ['curve.alpha1="x**2 + y**2 + 4"'], "curve", "built"),
    ],
}


def test_every_row_of_the_limits_table_has_its_case():
    documented = rows()
    assert len(documented) >= 20
    assert sorted(documented) == sorted(CASES), (set(documented) ^ set(CASES))


CHECKS = [(row, k, case) for row, cases in CASES.items() if isinstance(cases, list) for k, case in enumerate(cases)]


@pytest.mark.parametrize("row, k, case", CHECKS, ids=[f"{row} {k}" for row, k, _ in CHECKS])
def test_at_the_limit_accepted_one_past_it_refused(row, k, case):
    from curvetrack.experiments.runner import prepare_scenario

    scenario, accepted, refused, key = case[:4]

    def check(overrides):
        settings = load_scenario(str(ROOT / scenario), overrides)
        if case[4:] == ("built",):
            prepare_scenario(settings)

    check(accepted)
    with pytest.raises(ScenarioError) as error:
        check(refused)
    message = str(error.value)
    assert key in message, message
    assert "\n" not in message and "\x1b" not in message


def test_the_packing_bound():
    """robots.count in a start_box: the bound itself is not refused as not fitting, one more is."""
    from curvetrack.starts import packing_bound, sample_positions

    box, separation = (0.0, 3.0, 0.0, 3.0), 1.0
    bound = packing_bound(1, box, separation)
    try:
        sample_positions(np.random.default_rng(0), bound, box, separation)
    except ScenarioError as error:  # random sampling may not reach the bound: but it tried
        assert "cannot place" in str(error)
    with pytest.raises(ScenarioError, match=r"robots.count: .* cannot fit"):
        sample_positions(np.random.default_rng(0), bound + 1, box, separation)


def test_the_swarm_size():
    """curvetrack swarm: 32 agent processes per core, --max-agents raises it."""
    import os

    from curvetrack.swarm.launch import AGENTS_PER_CORE, check_size

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    check_size(AGENTS_PER_CORE * cores, max_memory=1e12)
    with pytest.raises(Exception, match=re.escape(f"at most {AGENTS_PER_CORE * cores}")):
        check_size(AGENTS_PER_CORE * cores + 1, max_memory=1e12)
    check_size(AGENTS_PER_CORE * cores + 1, max_memory=1e12, max_agents=AGENTS_PER_CORE * cores + 1)
