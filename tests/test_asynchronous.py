"""Asynchronous ADMM (mpc.synchrony = "async") and the "slow" fault, in process: with no latency
it receives every value in its own iteration, as the synchronous rounds do (bit for bit); with
latency it uses late values instead of losing them, never one older than the staleness bound;
a slow robot's messages miss synchronous rounds and reach asynchronous ones late; a robot that
crashed is seen by those that come within range afterwards (network.sense_stopped)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curvetrack.admm.network import Fault, FaultSchedule, NetworkSettings, SimulatedNetwork
from curvetrack.dmpc import DmpcController
from curvetrack.scenario.load import load_scenario

SMALL = "scenarios/dmpc-distributed-small.toml"
FAST = ['mpc.solver="fast"', "robots.count=6", "duration=3.0",
        "robots.positions=[[0.0, 1.3], [0.8, 1.3], [1.6, 1.3], [0.0, 2.1], [0.8, 2.1], [1.6, 2.1]]"]


def _run(*sets: str):
    """The controller of a 6-robot run, stepped over its cycles on the law's own motion (the
    plant's model, no noise): (thetas per cycle, the controller)."""
    scenario = load_scenario(SMALL, [*FAST, *sets])
    controller = DmpcController.from_scenario(scenario)
    positions = np.asarray(scenario.robots.positions if scenario.robots.positions is not None else
                           _starts(scenario), dtype=float)
    thetas = []
    for _ in range(int(round(scenario.duration / scenario.mpc.dt))):
        theta = controller.step(positions)
        thetas.append(theta)
        positions = controller.plant.trajectory(positions, theta, scenario.mpc.dt, 1, "rk4")[0]
    return np.array(thetas), controller


def _starts(scenario):
    from curvetrack.dmpc.blocks import compose

    return compose(scenario).initial_positions


def test_with_no_latency_asynchronous_admm_is_the_synchronous_one_bit_for_bit():
    """A network that loses nothing (made to exist by a fault at the very end) and no slow robot:
    every value arrives within its iteration, so both modes compute the same thetas."""
    late = 'fault=[{robot = 0, at = 2.9, kind = "stuck"}]'
    sync, _ = _run(late)
    asynchronous, controller = _run(late, 'mpc.synchrony="async"')
    assert controller.network is not None and controller.network.asynchronous
    np.testing.assert_array_equal(asynchronous, sync)


@settings(max_examples=6, deadline=None)
@given(staleness=st.integers(1, 3), delay=st.sampled_from([0.004, 0.007]))
def test_late_values_are_used_late_and_never_older_than_the_bound(staleness, delay):
    """With latency that passes the synchronous rounds' deadline (dt / 11 = 9 ms) now and then,
    synchronous ADMM loses those messages; asynchronous ADMM takes them in a later iteration, at
    most ``staleness`` of the sender's iterations old (it loses only the late state broadcasts,
    which both modes wait for until the deadline)."""
    sets = [f"network.delay={delay}", "network.jitter=0.006"]
    _, sync = _run(*sets)
    _, asynchronous = _run(*sets, 'mpc.synchrony="async"', f"mpc.staleness={staleness}")
    lost_sync, lost_async = int(sync.network.lost.sum()), int(asynchronous.network.lost.sum())
    assert asynchronous.network.oldest_used <= staleness
    assert lost_async < lost_sync
    assert asynchronous.network.oldest_used >= 1  # it did use late values


def test_a_slow_robot_misses_synchronous_rounds_and_reaches_asynchronous_ones_late():
    slow = 'fault=[{robot = 0, at = 0.0, kind = "slow", factor = 4.0}]'
    _, sync = _run(slow)
    _, asynchronous = _run(slow, 'mpc.synchrony="async"', "mpc.staleness=5")
    # synchronous: every ADMM message of robot 0 misses its round (the state broadcast does not)
    assert sync.network.lost[0] > 0 and sync.network.lost[1:].sum() == 0
    assert asynchronous.network.lost.sum() == 0 and asynchronous.network.oldest_used >= 1


def test_the_slow_factor_is_per_robot_and_from_its_time():
    schedule = FaultSchedule([Fault(robot=1, at=1.0, kind="slow", factor=3.0)], 3)
    np.testing.assert_array_equal(schedule.factor(0.5), [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(schedule.factor(1.0), [1.0, 3.0, 1.0])
    for bad in ({"kind": "slow"}, {"kind": "slow", "factor": 1.0}, {"kind": "crash", "factor": 2.0}):
        with pytest.raises(ValueError, match="factor"):
            Fault(robot=0, at=0.0, **bad)


@pytest.mark.parametrize("sense, seen", [(True, True), (False, False)])
def test_a_crashed_robot_is_seen_by_one_that_comes_within_range_afterwards(sense, seen):
    """Robot 1 crashes at t = 0 far from robot 0; later robot 0 is within range: with
    network.sense_stopped its sensors see it (it is in robot 0's problem, its state measured),
    without it robot 0 knows nothing of it (it never heard from it)."""
    network = SimulatedNetwork(NetworkSettings(sense_stopped=sense), 2, 0.1, 5,
                               [Fault(robot=1, at=0.0, kind="crash")])
    far = np.array([[0.0, 0.0], [5.0, 0.0]])
    near = np.array([[4.0, 0.0], [5.0, 0.0]])
    theta = np.full((2, 2), 0.5)
    network.begin(0, far, theta, 1.5, 1)
    network.end()
    view = network.begin(1, near, theta, 1.5, 1)
    assert (1 in view.nb.slots[0, 1:]) is seen
    if seen:
        slot = list(view.nb.slots[0]).index(1)
        np.testing.assert_array_equal(view.x0[0, slot], near[1])
