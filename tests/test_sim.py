"""The closed loop: no collision in a short distributed run; collisions are detected when they occur."""

import numpy as np
import pytest

from curvetrack.curves import named_curve
from curvetrack.dynamics import SingleIntegrator
from curvetrack.experiments.runner import run_scenario as run_dmpc
from curvetrack.fields import ParameterizedFieldLaw
from curvetrack.mpc import IpoptBackend, OcpSettings
from curvetrack.scenario import validate
from curvetrack.scenario.common import sample_positions
from curvetrack.sim.contacts import ContactLog, block_closest
from curvetrack.dmpc import DmpcBlocks, DmpcLoop
from curvetrack.sim.dmpc import simulate_dmpc

CENTRALIZED = DmpcLoop(mode="centralized")


def test_short_distributed_run_has_no_collision_and_converges():
    scenario = validate({"kind": "dmpc", "seed": 3, "duration": 6.0, "curve": {"name": "quartic-big"},
                         "robots": {"count": 8, "start_box": [-3.0, 3.0, -3.0, 3.0]}})
    result = run_dmpc(scenario)
    m = result.metrics
    assert m["collisions"] == 0 and m["min_pair_distance"] > 0.6
    assert m["min_margin"] == pytest.approx(m["min_pair_distance"] - 2 * 0.3, abs=1e-15) and m["min_margin"] > 0
    assert m["solver_failures"] == 0
    assert m["solves"] == 8 * 5 * 60
    assert result.W[-1] < 0.2 * result.W[0]
    assert result.position.shape == (61, 8, 2)


def test_collisions_are_counted_on_true_positions():
    """Without repulsion (eta3 = 0) two robots converging to one point of a circle collide."""
    plant = SingleIntegrator(ParameterizedFieldLaw(named_curve("circle")))  # radius 2
    start = np.array([[1.5, 0.0], [2.5, 0.0]])  # inside and outside, pure convergence
    ocp = OcpSettings(eta3=0.0, theta_d=(1.0, 0.0))
    config = DmpcBlocks(plant=plant, initial_positions=start, duration=1.0, ocp=ocp, loop=CENTRALIZED)
    trace = simulate_dmpc(config, IpoptBackend())
    assert trace.closest_pair_distance < 0.6 and trace.min_margin < 0  # they touched
    assert trace.collision_pairs == [(0, 1)] and set(trace.first_contact_s) == {"0-1"}
    # The closest distance per sample is over the sub-steps, so it shows the contact too.
    first = trace.first_contact_s["0-1"]
    assert trace.min_pair_distance[int(np.ceil(first / 0.1 - 1e-9))] < 0.6
    # Checked at the 0.1 s samples only, a subset of the same contacts (here the pair is still
    # in contact at a sample).
    assert trace.cycle_collision_pairs == [(0, 1)]
    # With repulsion (the default weights) the same start collides no more.
    config = DmpcBlocks(plant=plant, initial_positions=start, duration=1.0, loop=CENTRALIZED,
                        ocp=OcpSettings(theta_d=(1.0, 0.0)))
    assert simulate_dmpc(config, IpoptBackend()).collision_pairs == []


def _brute_force(positions, contact):
    """Every pair at every step: (closest per block, {pair: first flat step})."""
    blocks, steps, n = positions.shape[:3]
    flat = positions.reshape(blocks * steps, n, -1)
    distance = np.linalg.norm(flat[:, :, None] - flat[:, None], axis=-1) + np.where(np.eye(n, dtype=bool), np.inf, 0)
    closest = distance.reshape(blocks, steps, n, n).min(axis=(1, 2, 3))
    first = {}
    for step, i, j in zip(*np.nonzero(distance < contact)):
        if i < j:
            first.setdefault((int(i), int(j)), int(step))
    return closest, first


# 90 > DENSE: the k-d tree path on arrays; 300 > COMPILED: arrays alone
@pytest.mark.parametrize("n, dim", [(2, 2), (7, 3), (40, 2), (64, 3), (90, 3), (300, 2)])
def test_block_closest_equals_brute_force(n, dim):
    """The compiled check and the arrays' against every pair at every step, and against each other
    to the bit (the cascade's min_pair_distance must not depend on whether a compiler was there)."""
    rng = np.random.default_rng(n)
    for k in range(5):
        start = rng.uniform(0, 1.5 * np.sqrt(n), (n, dim))
        walk = np.cumsum(rng.normal(0, 0.03 * (1 + k), (6, 10, n, dim)), axis=1) + start  # 6 blocks of 10 steps
        expected, contacts = _brute_force(walk, 0.6)
        by_robot = np.ascontiguousarray(walk.transpose(0, 2, 1, 3)).transpose(0, 2, 1, 3)  # as the engine records
        results = [block_closest(walk, 0.6, compiled=compiled) for compiled in (True, False)]
        results.append(block_closest(by_robot, 0.6))
        for closest, pairs, first in results:
            np.testing.assert_allclose(closest, expected, rtol=1e-12)
            assert {tuple(p): f for p, f in zip(pairs.tolist(), first.tolist())} == contacts
        (_, pairs_arrays, first_arrays) = results[1]
        for closest, pairs, first in results:
            assert closest.tobytes() == results[1][0].tobytes()
            np.testing.assert_array_equal(pairs, pairs_arrays)
            np.testing.assert_array_equal(first, first_arrays)


def test_block_closest_with_a_non_finite_position_is_the_arrays_answer():
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(0, 0.03, (3, 10, 12, 3)), axis=1) + rng.uniform(0, 5, (12, 3))
    walk[2, 4:, 5] = np.nan
    compiled, arrays = block_closest(walk, 0.6), block_closest(walk, 0.6, compiled=False)
    np.testing.assert_array_equal(compiled[0], arrays[0])
    np.testing.assert_array_equal(compiled[1], arrays[1])


def test_block_closest_without_a_compiler_is_the_arrays(monkeypatch):
    from curvetrack.codegen import CompileError
    from curvetrack.sim import contacts

    def refuse(*args, **kwargs):
        raise CompileError("no compiler here")

    rng = np.random.default_rng(2)
    walk = np.cumsum(rng.normal(0, 0.05, (4, 10, 20, 3)), axis=1) + rng.uniform(0, 4, (20, 3))
    expected = block_closest(walk, 0.6, compiled=False)
    monkeypatch.setattr(contacts, "_LIBRARY", {})
    monkeypatch.setattr(contacts, "compile_library", refuse)
    got = block_closest(walk, 0.6)
    assert contacts._LIBRARY == {"library": None}
    assert got[0].tobytes() == expected[0].tobytes()
    np.testing.assert_array_equal(got[1], expected[1])


def test_contact_log_keeps_first_contact_times():
    log = ContactLog(0.6)
    positions = np.array([[[[0.0, 0.0], [1.0, 0.0]], [[0.0, 0.0], [0.5, 0.0]]],
                          [[[0.0, 0.0], [0.4, 0.0]], [[0.0, 0.0], [2.0, 0.0]]]])  # (2 blocks, 2 steps, 2, 2)
    closest = log.blocks(positions, np.array([[0.1, 0.2], [0.3, 0.4]]))
    np.testing.assert_allclose(closest, [0.5, 0.4])
    assert log.pairs == [(0, 1)] and log.first_contact_s == {"0-1": 0.2}
    assert log.instant(np.zeros((1, 2)), 0.0) == np.inf


def test_initial_positions_are_seeded_and_separated():
    a = sample_positions(np.random.default_rng(4), 30, (-4, 4, -4, 6), 0.8)
    b = sample_positions(np.random.default_rng(4), 30, (-4, 4, -4, 6), 0.8)
    np.testing.assert_array_equal(a, b)
    d = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(30) * 99
    assert d.min() >= 0.8
    assert np.all((a[:, 0] > -4) & (a[:, 0] < 4) & (a[:, 1] > -4) & (a[:, 1] < 6))


def test_noise_power_in_decibels():
    for db, sigma in [(-23, 0.0708), (-18, 0.1259), (-13, 0.2239)]:
        scenario = validate({"kind": "dmpc", "curve": {"name": "circle"}, "noise": {"power_db": db}})
        assert scenario.noise.sigma == pytest.approx(sigma, abs=1e-4)


def test_noise_is_seeded_and_reaches_only_the_controller():
    base = {"kind": "dmpc", "seed": 2, "duration": 0.5, "curve": {"name": "quartic-big"},
            "robots": {"count": 4, "start_box": [-3.0, 3.0, -3.0, 3.0]}, "noise": {"power_db": -13.0}}
    first, second = run_dmpc(validate(base)), run_dmpc(validate(base))
    np.testing.assert_array_equal(first.position, second.position)
    clean = run_dmpc(validate({**base, "noise": {}}))
    np.testing.assert_array_equal(first.position[0], clean.position[0])
    assert not np.allclose(first.position[-1], clean.position[-1])


@pytest.mark.parametrize(
    "override",
    [
        {"mpc": {"apply": "z"}},
        {"mpc": {"admm_reset": "previous"}},
        {"mpc": {"exponential_form": "5.9"}},
        {"mpc": {"quadrature": "right", "avoidance": "set"}},
        {"mpc": {"convergence": "linear"}},
        {"simulation": {"integrator": "euler", "substeps": 1}},
        {"mpc": {"mode": "centralized", "central_repulsion": "all"}},
        {"robots": {"count": 3, "positions": [[1.0, 0.0], [1.5, 0.5], [-1.0, 1.0]], "dynamics": "double"}},
    ],
    ids=lambda o: "-".join(f"{k}.{'.'.join(v)}" for k, v in o.items()),
)
def test_every_reading_option_runs(override):
    table = {"kind": "dmpc", "seed": 1, "duration": 0.5, "curve": {"name": "quartic-big"},
             "robots": {"count": 4, "start_box": [-3.0, 3.0, -3.0, 3.0]}}
    for key, value in override.items():
        table[key] = {**table.get(key, {}), **value}
    result = run_dmpc(validate(table))
    assert result.metrics["solver_failures"] == 0
    assert np.all(np.isfinite(result.position)) and np.all(np.abs(result.arrays["theta"]) <= 1.0)


def test_a_single_robot_writes_strict_json(tmp_path):
    import json

    result = run_dmpc(validate({"kind": "dmpc", "duration": 0.3, "curve": {"name": "circle"},
                                "robots": {"count": 1, "positions": [[3.0, 0.0]]}}))
    result.save(tmp_path, plots=True)
    metrics = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert metrics["min_pair_distance"] is None and metrics["min_margin"] is None and metrics["collisions"] == 0
    assert "min pair distance -" in result.summary()


def test_contacts_at_the_cycles_are_those_of_the_samples_and_robots_off_the_curve_are_counted():
    """Two measures a run's metrics add (the dissertation's statements use both): the pairs in
    contact at the cycle samples t = k dt, against a brute-force check of the saved samples, a
    subset of the sub-step contacts; the robots off the curve at t_f (alpha^2 >= 0.01), against
    alpha of the saved last positions."""
    from curvetrack.experiments.metrics import OFF_CURVE

    table = {"kind": "dmpc", "seed": 100, "duration": 8.0, "curve": {"name": "quartic-small"},
             "robots": {"count": 12, "dynamics": "double"}, "mpc": {"avoidance": "set", "horizon": 0.3,
                                                                     "solver": "fast"}}
    result = run_dmpc(validate(table))
    m = result.metrics
    touching = set()
    for sample in result.position:
        d = np.linalg.norm(sample[:, None] - sample[None], axis=-1)
        rows, cols = np.nonzero(np.triu(d < 0.6, 1))
        touching |= set(zip(rows.tolist(), cols.tolist()))
    assert m["collisions_at_cycles"] == len(touching) >= 1  # this seed's robots 0 and 11 touch at 5.55 s
    assert touching <= {tuple(pair) for pair in m["collision_pairs"]}
    alpha = named_curve("quartic-small").alpha(result.position[-1])
    assert m["robots_off_curve"] == int(np.sum(alpha**2 >= OFF_CURVE))
    assert 0 < m["robots_off_curve"] <= 12  # after 8 s some robots are still on their way
