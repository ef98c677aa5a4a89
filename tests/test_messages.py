"""The swarm's typed messages: every kind round-trips through its codec, a message of another
version or a malformed one is refused in one line, and a world and an agent of different
versions refuse each other when the agent joins (real processes over Zenoh on loopback)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from curvetrack.swarm import messages as m

FINITE = st.floats(-1e6, 1e6, allow_nan=False)
ENV = {**os.environ, "CURVETRACK_THREADS": "1", "MPLBACKEND": "Agg"}


def _same(a, b) -> bool:
    assert type(a) is type(b)
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        else:
            assert x == y, name
    return True


@settings(max_examples=50, deadline=None)
@given(d=st.sampled_from([2, 4]), values=st.lists(FINITE, min_size=12, max_size=12), counts=st.lists(
    st.integers(0, 10**6), min_size=4, max_size=4), solves=st.integers(0, 25), robot=st.integers(0, 100000))
def test_every_kind_round_trips(d, values, counts, solves, robot):
    v = np.asarray(values)
    rng = np.random.default_rng(solves)
    every = [
        m.State(v[:d], float(v[d])),
        m.State(v[:d], float(v[d]), np.arange(solves % 5), np.arange(solves % 3), np.arange(solves % 3) == 1,
                np.tile(v[:d], (solves % 3, 1))),
        m.Iterate(robot, v[:2], v[2:4], v[4:6]), m.Broadcast(v[:d], v[d:d + 2]), m.Proposal(v[:2], v[2:4]), m.Consensus(v[:2]),
        m.Lost(), m.NotPartner(), m.Hello(), m.Join(robot), m.Welcome(robot),
        m.Theta(v[:2], *counts, float(v[5]), rng.uniform(0, 1, solves), rng.uniform(size=solves) > 0.5),
        m.Sense(float(v[0]), float(v[1]), v[2:4], np.arange(1 + solves % 4) * 7, rng.normal(size=(1 + solves % 4, 2)),
                rng.normal(size=(1 + solves % 4, 2))),
        m.Command(v[:2], counts[0] % 4, counts[1]),
    ]
    for message in every:
        payload = m.encode(message)
        assert payload[0] == m.VERSION and payload[1] == message.CODE
        assert _same(m.decode(payload), message)


def test_another_version_and_malformed_payloads_are_refused_in_one_line():
    with pytest.raises(m.MessageError) as other:
        m.decode(m.encode(m.Join(3), version=m.VERSION + 1))
    text = str(other.value)
    assert len(text.splitlines()) == 1 and f"version {m.VERSION + 1}" in text and "same curvetrack" in text
    for payload in (b"", b"\x01", m.encode(m.Proposal(np.zeros(2), np.zeros(2)))[:-8], bytes([m.VERSION, 99]),
                    m.encode(m.Consensus(np.zeros(2))) + b"\x00" * 3):
        with pytest.raises(m.MessageError) as bad:
            m.decode(payload)
        assert len(str(bad.value).splitlines()) == 1
    theta = m.encode(m.Theta(np.zeros(2), 1, 0, 3, 0, 0.01, np.zeros(4), np.ones(4, dtype=bool)))
    with pytest.raises(m.MessageError):
        m.decode(theta[:-8])  # one success short: the count no longer matches
    sense = m.encode(m.Sense(0.1, 0.01, np.zeros(2), np.array([3, 5]), np.zeros((2, 2)), np.zeros((2, 2))))
    for payload in (sense[:-8], sense + b"\x00" * 8, m.encode(m.Sense(0.1, 0.01, np.zeros(2), np.zeros(0, dtype=int),
                                                                      np.zeros((0, 2)), np.zeros((0, 2))))):
        with pytest.raises(m.MessageError):  # a row short, one too many, nobody (robot i itself must come first)
            m.decode(payload)


def _world(port: int, run: str, tmp_path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "curvetrack.cli", "world", "dmpc-distributed-small", "--listen",
                             f"tcp/127.0.0.1:{port}", "--run", run, "--set", "robots.count=2", "--set", "duration=1.0",
                             "--set", 'mpc.solver="fast"', "--wait", "30", "--out", str(tmp_path / "out"), "-q"],
                            env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.timeout(120)
def test_a_world_refuses_an_agent_of_another_version(tmp_path):
    from curvetrack.swarm.bus import Keys, claimed, free_port, open_session

    port, run = free_port(), "versions-world"
    world = _world(port, run, tmp_path)
    keys = Keys(run)
    session = open_session(listen=["tcp/127.0.0.1:0"], connect=[f"tcp/127.0.0.1:{port}"])
    try:
        deadline = time.monotonic() + 60
        while not claimed(session, keys.alive_world(), timeout=0.3):
            assert time.monotonic() < deadline and world.poll() is None, world.communicate()
        for _ in range(100):  # until the world has heard it (a put before the route exists is lost)
            session.put(keys.join(0), m.encode(m.Join(0), version=m.VERSION + 1))
            if world.poll() is not None:
                break
            time.sleep(0.1)
        _, err = world.communicate(timeout=60)
    finally:
        session.close()
        if world.poll() is None:
            world.kill()
    lines = err.strip().splitlines()
    assert world.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith("curvetrack: error: world: refused an agent (0)") and f"version {m.VERSION + 1}" in lines[0]
    assert not (tmp_path / "out").exists()


@pytest.mark.timeout(120)
def test_an_agent_refuses_a_world_of_another_version(tmp_path):
    from curvetrack.swarm.bus import Keys, free_port, open_session

    port, run = free_port(), "versions-agent"
    keys = Keys(run)
    session = open_session(listen=[f"tcp/127.0.0.1:{port}"])  # a world of another version, by hand
    token = session.liveliness().declare_token(keys.alive_world())
    stop = threading.Event()

    def welcome(sample) -> None:
        session.put(keys.welcome(0), m.encode(m.Welcome(0), version=m.VERSION + 1))

    subscriber = session.declare_subscriber(keys.join(0), welcome)
    try:
        agent = subprocess.run([sys.executable, "-m", "curvetrack.cli", "agent", "dmpc-distributed-small", "--robot", "0",
                                "--connect", f"tcp/127.0.0.1:{port}", "--run", run, "--set", "robots.count=2",
                                "--wait", "30"], env=ENV, capture_output=True, text=True, timeout=100)
    finally:
        stop.set()
        subscriber.undeclare()
        token.undeclare()
        session.close()
    lines = agent.stderr.strip().splitlines()
    assert agent.returncode == 2 and len(lines) == 1, agent.stderr
    assert lines[0].startswith("curvetrack: error: agent 0: a message of version") and "same curvetrack" in lines[0]
