"""The communication and fault model of the distributed MPC (curvetrack.admm.network,
docs/explanation/network.md): lost and late messages, stale and dropped values, presumed-dead neighbours
as fixed obstacles, crashed, silent and stuck robots."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curvetrack.admm.agent import AgentBatch, fuse, neighbourhood, neighbourhood_from_pairs, update_duals
from curvetrack.admm.network import NetworkSettings, SimulatedNetwork, directed_neighbourhood
from curvetrack.dmpc import compose
from curvetrack.mpc.backends import IpoptBackend, backend_for
from curvetrack.mpc.fast import FastBackend
from curvetrack.mpc.problem import build_local_problem
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.dmpc import simulate_dmpc

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")
# three robots in a row, 0.7 m apart (all within range 1.5 m of the middle one), on the small curve
ROW = ["robots.count=3", "robots.positions=[[0.0, 1.3], [0.7, 1.3], [1.4, 1.0]]", 'mpc.solver="fast"']


def run(sets: list[str], **changes):
    scenario = load_scenario(SMALL, sets)
    config = compose(scenario)
    if changes:
        config = dataclasses.replace(config, **changes)
    return scenario, simulate_dmpc(config, backend_for(scenario.mpc))


@pytest.mark.parametrize("dynamics, avoidance, reset", [("single", "exponential", "zero"), ("single", "set", "zero"),
                                                        ("double", "set", "previous")])
def test_a_network_that_loses_nothing_gives_the_perfect_runs_theta_exactly(dynamics, avoidance, reset):
    """The network path (every message through SimulatedNetwork, none lost) and the perfect path
    are one computation: the same theta, bit for bit."""
    sets = [f'robots.dynamics="{dynamics}"', f'mpc.avoidance="{avoidance}"', f'mpc.admm_reset="{reset}"',
            "duration=3.0", 'mpc.solver="fast"', "robots.count=8", "network.loss=1e-300"]
    _, lossy = run(sets)
    _, perfect = run(sets, network=None)
    assert lossy.messages_sent > 0 and lossy.messages_lost.sum() == 0
    assert perfect.messages_sent == 0
    np.testing.assert_array_equal(lossy.theta, perfect.theta)


def test_symmetric_sets_give_the_same_layout_as_the_perfect_neighbourhood():
    rng = np.random.default_rng(3)
    positions = rng.uniform(-2, 2, size=(15, 2))
    nb = neighbourhood(positions, 1.5)
    members = np.zeros((15, 15), dtype=bool)
    rows, cols = np.nonzero(nb.mask[:, 1:])
    members[rows, nb.slots[rows, cols + 1]] = True
    directed = directed_neighbourhood(members, members)
    np.testing.assert_array_equal(directed.slots, nb.slots)
    np.testing.assert_array_equal(directed.reverse, nb.reverse)
    np.testing.assert_array_equal(directed.counts, nb.counts)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 9), st.integers(0, 2**31 - 1))
def test_one_sided_sets_route_each_message_to_the_writers_slot_or_nowhere(n, seed):
    """A message i writes in its slot for j arrives in j's slot for i when j counts i as a
    partner, and is not used otherwise."""
    rng = np.random.default_rng(seed)
    members = rng.random((n, n)) < 0.5
    partners = members & (rng.random((n, n)) < 0.7)
    nb = directed_neighbourhood(members, partners)
    outgoing = np.zeros(nb.slots.shape + (2,))
    for i in range(n):
        for s in range(1, nb.counts[i] + 1):
            outgoing[i, s] = (i, nb.slots[i, s])
    incoming, arrived = nb.deliver(outgoing)
    for j in range(n):
        assert arrived[j, 0]
        for s in range(1, nb.counts[j] + 1):
            i = nb.slots[j, s]
            expect = bool(members[i, j] and partners[j, i])
            assert arrived[j, s] == expect
            if expect:
                assert tuple(incoming[j, s]) == (i, j)


def test_losses_and_deadlines_happen_at_their_rates():
    """Independent losses at p; latency uniform in [delay - jitter, delay + jitter] against the
    deadline: P(late) = (delay + jitter - deadline) / (2 jitter) = 0.25 here."""
    count, messages = 20, 200_000
    sender = np.arange(messages) % count
    receiver = (sender + 1) % count
    lossy = SimulatedNetwork(NetworkSettings(loss=0.3, seed=5), count, 0.1, 5)
    arrived = lossy.transmit(sender, receiver)
    assert abs((~arrived).mean() - 0.3) < 0.005  # 5 sigma is 0.0051
    late = SimulatedNetwork(NetworkSettings(delay=0.01, jitter=0.01, round_deadline=0.015, seed=5), count, 0.1, 5)
    assert abs((~late.transmit(sender, receiver)).mean() - 0.25) < 0.005
    default = SimulatedNetwork(NetworkSettings(delay=0.005), count, 0.1, 4)
    assert default.deadline == pytest.approx(0.1 / 9)  # dt shared by the 2 n_max + 1 rounds
    assert default.transmit(sender, receiver).all()
    assert lossy.sent.sum() == messages and lossy.lost.sum() == 0  # lost counts when a cycle ends
    assert lossy._lost_now.sum() == (~arrived).sum()


def test_the_same_seed_gives_the_same_losses_and_another_seed_others():
    sets = [*ROW, "duration=2.0", "network.loss=0.4"]
    _, a = run([*sets, "network.seed=7"])
    _, b = run([*sets, "network.seed=7"])
    _, c = run([*sets, "network.seed=8"])
    np.testing.assert_array_equal(a.messages_lost, b.messages_lost)
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.messages_lost, c.messages_lost)


def _agents(theta, y, z, fixed=None):
    slots = np.array([[0, 1, 2]])
    return AgentBatch(slots=slots, x0=np.zeros((1, 3, 2)), theta=theta, y=y, z=z, rho=2.0, fixed=fixed)


def test_stale_and_drop_differ_only_where_a_consensus_value_is_missing():
    theta = np.array([[[0.5, 0.5], [0.2, -0.1], [0.4, 0.3]]])
    y = np.array([[[0.1, 0.0], [0.2, 0.2], [-0.3, 0.1]]])
    held = np.array([[[0.0, 0.0], [0.1, 0.1], [0.6, 0.6]]])
    received = np.array([[[0.45, 0.5], [0.25, 0.0], [9.0, 9.0]]])  # slot 2's did not come
    arrived = np.array([[True, True, False]])
    stale = update_duals(_agents(theta, y, held), received, arrived, "stale")
    drop = update_duals(_agents(theta, y, held), received, arrived, "drop")
    for got in (stale, drop):  # what arrived is used the same way
        np.testing.assert_allclose(got.z[0, :2], received[0, :2])
        np.testing.assert_allclose(got.y[0, :2], y[0, :2] + 2.0 * (theta[0, :2] - received[0, :2]))
    np.testing.assert_allclose(stale.z[0, 2], held[0, 2])  # the held z, and the dual still moves
    np.testing.assert_allclose(stale.y[0, 2], y[0, 2] + 2.0 * (theta[0, 2] - held[0, 2]))
    np.testing.assert_allclose(drop.z[0, 2], held[0, 2])  # left as it was
    np.testing.assert_allclose(drop.y[0, 2], y[0, 2])
    # a fixed slot (presumed dead) stays out: y = z = 0
    fixed = update_duals(_agents(theta, y, held, fixed=np.array([[False, False, True]])), received, arrived, "stale")
    np.testing.assert_array_equal(fixed.y[0, 2], 0.0)
    np.testing.assert_array_equal(fixed.z[0, 2], 0.0)
    # the fusion leaves out what is not valid, never itself
    z = fuse(_agents(theta, y, held), theta, y, np.array([[False, True, False]]))
    np.testing.assert_allclose(z[0], (theta[0, 0] + y[0, 0] / 2 + theta[0, 1] + y[0, 1] / 2) / 2)


@pytest.mark.parametrize("dynamics", ["single", "double"])
def test_a_fixed_slot_is_held_at_zero_and_both_backends_agree(dynamics):
    """A presumed-dead neighbour: lb = ub = 0 on its theta, in the fast driver and in Ipopt."""
    scenario = load_scenario(SMALL, [f'robots.dynamics="{dynamics}"'])
    blocks = compose(scenario)
    plant, ocp = blocks.plant, blocks.ocp
    problems = {n: build_local_problem(plant, ocp, n) for n in range(3)}
    d = plant.state_dim
    x0 = np.zeros((2, 3, d))
    x0[:, 0, :2], x0[:, 1, :2], x0[:, 2, :2] = [0.0, 1.3], [0.7, 1.3], [-0.6, 1.2]
    y, z = np.zeros((2, 3, 2)), np.zeros((2, 3, 2))
    theta0 = np.full((2, 3, 2), 0.5)
    counts = np.array([2, 2])
    fixed = np.array([[False, True, False], [False, False, False]])
    fast = FastBackend(threads=1).solve_agents(problems.__getitem__, x0, y, z, theta0, counts, fixed=fixed)
    assert fast.success.all()
    assert np.all(fast.theta[0, 2:4] == 0.0) and np.any(fast.theta[1, 2:4] != 0.0)
    from curvetrack.admm.agent import local_groups

    groups, _ = local_groups(x0, y, z, theta0, counts, problems.__getitem__, fixed)
    ipopt = IpoptBackend().solve(*groups[0][:3], bounds=groups[0][3])
    assert ipopt.success.all()
    np.testing.assert_allclose(ipopt.theta, fast.theta, atol=1e-6)


def test_a_crashed_robot_stops_sends_nothing_and_is_presumed_dead_after_the_timeout():
    at, timeout = 0.5, 3
    sets = [*ROW, "duration=2.0", f'fault=[{{robot=1, at={at}, kind="crash"}}]', f"network.timeout={timeout}"]
    _, trace = run(sets)
    k = int(round(at / 0.1))
    assert np.all(trace.position[k:, 1] == trace.position[k, 1])  # stopped where it was
    assert trace.presumed_dead[1] == pytest.approx(at + timeout * 0.1)
    assert np.isnan(trace.presumed_dead[[0, 2]]).all()
    assert trace.messages_lost.sum() == 0  # no loss: a crashed robot sends nothing, loses nothing
    assert len(trace.collision_pairs) == 0


def test_a_silent_robot_loses_everything_it_sends_and_keeps_moving():
    sets = [*ROW, "duration=2.0", 'fault=[{robot=1, at=0.5, kind="silent"}]']
    _, trace = run(sets)
    assert trace.messages_lost[5:, 1].sum() > 0 and trace.messages_lost[5:, [0, 2]].sum() == 0
    assert trace.messages_lost[:5].sum() == 0
    assert np.linalg.norm(trace.position[-1, 1] - trace.position[5, 1]) > 0.1
    assert trace.presumed_dead[1] == pytest.approx(0.8)


def test_a_stuck_robot_stays_put_but_keeps_talking():
    sets = [*ROW, "duration=2.0", 'fault=[{robot=2, at=0.3, kind="stuck"}]']
    _, trace = run(sets)
    assert np.all(trace.position[3:, 2] == trace.position[3, 2])
    assert np.isnan(trace.presumed_dead).all()
    assert trace.messages_sent > 0 and trace.messages_lost.sum() == 0


@pytest.mark.parametrize("rule, positions", [("stale", "messages"), ("drop", "messages"), ("stale", "sensed")])
def test_heavy_loss_keeps_theta_finite_within_bounds_and_no_collision(rule, positions):
    sets = ['mpc.solver="fast"', "duration=10.0", "network.loss=0.5", f'network.on_loss="{rule}"',
            f'network.positions="{positions}"']
    scenario, trace = run(sets)
    assert np.all(np.isfinite(trace.theta)) and np.abs(trace.theta).max() <= scenario.mpc.theta_max
    assert len(trace.collision_pairs) == 0
    assert 0.45 < trace.messages_lost.sum() / trace.messages_sent < 0.55


def test_the_run_records_and_saves_the_network_counts(tmp_path, run_main):
    out = tmp_path / "run"
    code, _, err = run_main(["run", SMALL, "--out", str(out), "-q", "--set", "duration=2.0", "--set", 'mpc.solver="fast"',
                             "--set", "network.loss=0.2", "--set", 'fault=[{robot=3, at=0.5, kind="crash"}]'])
    assert code == 0, err
    import json

    metrics = json.loads((out / "metrics.json").read_text())
    arrays = np.load(out / "trajectory.npz")
    assert arrays["messages_lost"].shape == (20, 12)
    assert metrics["messages_lost"] == int(arrays["messages_lost"].sum()) > 0
    assert metrics["messages_sent"] > metrics["messages_lost"]
    assert len(metrics["presumed_dead"]) == 12
    dead = metrics["presumed_dead"][3]
    assert dead is None or dead >= 0.5


BAD = [
    (["--set", "network.loss=1.5"], "network.loss"),
    (["--set", "network.loss=-0.1"], "network.loss"),
    (["--set", "network.delay=-0.1"], "network.delay"),
    (["--set", "network.jitter=-1.0"], "network.jitter"),
    (["--set", "network.round_deadline=0.0"], "network.round_deadline"),
    (["--set", "network.timeout=0"], "network.timeout"),
    (["--set", 'network.on_loss="ignore"'], "network.on_loss"),
    (["--set", 'network.positions="gps"'], "network.positions"),
    (["--set", "network.lose=0.1"], "network.lose"),
    (["--set", 'fault=[{robot=12, at=1.0, kind="crash"}]'], "fault.robot"),
    (["--set", 'fault=[{robot=-1, at=1.0, kind="crash"}]'], "fault.robot"),
    (["--set", 'fault=[{robot=0, at=40.0, kind="crash"}]'], "fault.at"),
    (["--set", 'fault=[{robot=0, at=-1.0, kind="crash"}]'], "fault.at"),
    (["--set", 'fault=[{robot=0, at=1.0, kind="explode"}]'], "fault.kind"),
    (["--set", 'fault=[{robot=0, at=1.0}]'], "fault.kind"),
    (["--set", 'mpc.mode="centralized"', "--set", "network.loss=0.1"], "network"),
    (["--set", "mpc.max_neighbours=0"], "mpc.max_neighbours"),
    (["--set", "scale.length=0.0"], "scale.length"),
]


@pytest.mark.parametrize("args, key", BAD, ids=[key + ":" + a[-1] for a, key in BAD])
def test_bad_network_and_fault_keys_are_refused_in_one_line_and_nothing_is_written(args, key, tmp_path, refused_in_one_line):
    out = tmp_path / "run"
    refused_in_one_line(["run", SMALL, "--out", str(out), *args], key, out)


def test_neighbourhood_from_pairs_is_unchanged_by_the_directed_layout():
    slots = neighbourhood_from_pairs(4, np.array([0, 1]), np.array([1, 3]))
    members = np.zeros((4, 4), dtype=bool)
    members[0, 1] = members[1, 0] = members[1, 3] = members[3, 1] = True
    directed = directed_neighbourhood(members, members)
    np.testing.assert_array_equal(slots.slots, directed.slots)
    np.testing.assert_array_equal(slots.reverse, directed.reverse)


def test_a_user_loop_with_the_scenarios_network_gives_the_simulators_theta():
    """DmpcController.from_scenario builds the scenario's network (same seed): a user's loop that
    stops the stuck robot's body as the simulator does applies the simulator's theta."""
    from curvetrack.dmpc import DmpcController
    from curvetrack.admm.network import FaultSchedule

    sets = ['mpc.solver="fast"', "duration=3.0", "robots.count=6", "network.loss=0.3",
            'fault=[{robot=1, at=1.0, kind="stuck"}, {robot=4, at=1.5, kind="silent"}]']
    scenario = load_scenario(SMALL, sets)
    config = compose(scenario)
    trace = simulate_dmpc(config, backend_for(scenario.mpc))
    controller = DmpcController.from_scenario(scenario)
    faults = FaultSchedule(scenario.fault, 6)
    state = controller.plant.initial_state(config.initial_positions)
    applied = []
    for k in range(config.cycles):
        theta = controller.step(state[:, :2])
        applied.append(theta)
        after = controller.plant.trajectory(state, theta, 0.1, config.integration.substeps, "rk4")[-1]
        stopped = faults.stopped(k * 0.1)
        after[stopped] = state[stopped]
        state = after
    np.testing.assert_allclose(np.array(applied), trace.theta, atol=1e-12, rtol=0)
    assert controller.network.sent.sum() == trace.messages_sent


def test_a_delay_past_the_round_deadline_is_warned_about_and_loses_everything():
    from curvetrack.experiments.dmpc import DMPC

    scenario = load_scenario(SMALL, ['mpc.solver="fast"', "network.delay=0.05", "duration=1.0"])
    warnings = DMPC.preflight(scenario)
    assert any(w.startswith("network.delay:") for w in warnings)
    _, trace = run(['mpc.solver="fast"', "network.delay=0.05", "duration=1.0"])
    assert trace.messages_sent > 0 and trace.messages_lost.sum() == trace.messages_sent
    assert not DMPC.preflight(load_scenario(SMALL, ['mpc.solver="fast"', "network.delay=0.005"]))
