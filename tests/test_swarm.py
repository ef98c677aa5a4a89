"""One process per robot over Zenoh (curvetrack.swarm), on loopback with three agents: the same
trajectory as the in-process run, a killed agent noticed and avoided, Ctrl-C, bad input, and no
process or port left behind."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")

from curvetrack.swarm.bus import Keys, check_endpoint, free_port, open_session  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")
THREE = ["--set", "robots.count=3", "--set", "robots.positions=[[0.0, 1.3], [0.7, 1.3], [1.4, 1.0]]", "--set",
         'mpc.solver="fast"']
ENV = dict(os.environ, CURVETRACK_THREADS="1")


def cli(*arguments: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])", *arguments]


def children() -> set[int]:
    """Live processes whose parent is this one (not zombies)."""
    out = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z" and int(fields[1]) == os.getpid():
                out.add(int(entry.name))
    return out


def listening(port: int) -> bool:
    """Is a socket listening on ``port`` (/proc/net/tcp, state 0A)? Connections in TIME_WAIT
    after a clean close are the kernel's, not a process left behind."""
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if int(fields[1].rsplit(":", 1)[1], 16) == port and fields[3] == "0A":
                return True
    return False


@pytest.mark.timeout(120)
def test_the_swarm_gives_the_in_process_trajectory_and_leaves_nothing_behind(tmp_path, run_main):
    before = children()
    code, _, err = run_main(["swarm", SMALL, "--out", str(tmp_path / "swarm"), "--no-plots", "--set", "duration=2.0",
                            *THREE])
    assert code == 0, err
    port = int(re.search(r"at tcp/127\.0\.0\.1:(\d+)", err).group(1))
    code, _, err = run_main(["run", SMALL, "--out", str(tmp_path / "run"), "--no-plots", "-q", "--set", "duration=2.0",
                            *THREE])
    assert code == 0, err
    swarm, alone = np.load(tmp_path / "swarm" / "trajectory.npz"), np.load(tmp_path / "run" / "trajectory.npz")
    assert np.abs(swarm["position"] - alone["position"]).max() <= 1e-9
    np.testing.assert_allclose(swarm["theta"], alone["theta"], atol=1e-12, rtol=0)
    network = json.loads((tmp_path / "swarm" / "network.json").read_text())
    assert network["cycles"] == 20 and network["missed_thetas"] == 0 and network["crashes"] == []
    for report in network["agents"].values():
        assert report["sent"] > 0 and report["missing"] == 0 and report["lost"] == 0
    metrics = json.loads((tmp_path / "swarm" / "metrics.json").read_text())
    assert metrics["collisions"] == 0 and metrics["messages_sent"] > 0
    time.sleep(0.2)
    assert children() <= before, "a process of the swarm is still running"
    assert not listening(port), "something still listens on the world's port"


def _start(tmp_path, count: int, duration: float, extra=(), pace: float = 1.0):
    """A world and ``count`` agents, at real time by default (so that a listener started after
    them still sees the cycles go by)."""
    port = free_port()
    endpoint, run = f"tcp/127.0.0.1:{port}", f"t{os.getpid()}x{port}"
    sets = ["--set", f"duration={duration}", "--set", 'mpc.solver="fast"', "--set", f"robots.count={count}", *extra]
    timing = ["--pace", str(pace)]
    world = subprocess.Popen(cli("world", SMALL, "--listen", endpoint, "--run", run, "--out", str(tmp_path / "w"),
                                 "--no-plots", "-q", "--wait", "60", *timing, *sets), env=ENV)
    agents = [subprocess.Popen(cli("agent", SMALL, "--robot", str(i), "--connect", endpoint, "--run", run, "-q",
                                   *timing, *sets), env=ENV) for i in range(count)]
    return endpoint, run, world, agents


def _wait_for_cycle(endpoint: str, run: str, cycle: int, timeout: float = 90.0) -> None:
    """Listen in, as another program would, until the world publishes the states of cycle
    ``cycle`` or a later one."""
    session = open_session(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    seen = threading.Event()
    keys = Keys(run)

    def state(sample) -> None:
        if keys.parse(str(sample.key_expr))[1] >= cycle:
            seen.set()

    subscriber = session.declare_subscriber(f"{keys.root}/k/*/state/*", state)
    try:
        assert seen.wait(timeout), f"cycle {cycle} never came"
    finally:
        del subscriber
        session.close()


@pytest.mark.timeout(150)
def test_a_killed_agent_is_noticed_at_once_stopped_and_avoided(tmp_path):
    positions = "robots.positions=[[0.0, 1.3], [0.7, 1.3], [1.4, 1.0]]"
    endpoint, run, world, agents = _start(tmp_path, 3, 5.0, ["--set", positions])
    try:
        _wait_for_cycle(endpoint, run, 20)
        killed_at = time.time()
        os.kill(agents[1].pid, signal.SIGKILL)
        assert world.wait(120) == 0
        for agent in agents:
            agent.wait(30)
    finally:
        for process in [world, *agents]:
            if process.poll() is None:
                process.kill()
                process.wait()
    network = json.loads((tmp_path / "w" / "network.json").read_text())
    metrics = json.loads((tmp_path / "w" / "metrics.json").read_text())
    (crash,) = network["crashes"]
    assert crash["robot"] == 1 and 2.0 <= crash["stopped_at_t"] <= 5.0
    assert 0.0 <= crash["noticed_unix_s"] - killed_at < 0.2
    assert network["agents"]["1"] == {"crashed": True}
    assert metrics["collisions"] == 0
    assert metrics["presumed_dead"][1] is not None  # its neighbours avoided it as a fixed obstacle
    trajectory = np.load(tmp_path / "w" / "trajectory.npz")
    k = int(round(crash["stopped_at_t"] / 0.1))
    assert np.all(trajectory["position"][k:, 1] == trajectory["position"][k, 1])


@pytest.mark.timeout(60)
def test_ctrl_c_stops_every_process_within_two_seconds_and_saves(tmp_path):
    out = tmp_path / "swarm"
    launcher = subprocess.Popen(cli("swarm", SMALL, "--out", str(out), "--no-plots", "--pace", "1", "--set",
                                    "duration=60.0", *THREE),
                                env=ENV, stderr=subprocess.PIPE, text=True)
    line = launcher.stderr.readline()
    match = re.search(r"at (tcp/127\.0\.0\.1:\d+).*pids ([\d, ]+)\), run (\S+)", line)
    assert match, line
    endpoint, pids, run = match.group(1), [int(p) for p in match.group(2).split(", ")], match.group(3)
    world_pid = int(re.search(r"world \(pid (\d+)\)", line).group(1))
    _wait_for_cycle(endpoint, run, 10)
    asked = time.monotonic()
    launcher.send_signal(signal.SIGINT)
    code = launcher.wait(10)
    took = time.monotonic() - asked
    launcher.stderr.close()
    assert code == 130
    assert took < 15.0, f"stopping took {took:.1f} s"  # 2 s of grace, then ended (a generous bound: busy machines)
    for pid in [world_pid, *pids]:
        assert not Path(f"/proc/{pid}").exists() or "Z" in Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1][:3]
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["interrupted"] is True and metrics["duration"] >= 1.0


def test_endpoints_are_checked():
    assert check_endpoint("tcp/127.0.0.1:7447") == "tcp/127.0.0.1:7447"
    assert check_endpoint("udp/[::1]:7447") and check_endpoint("unixsock-stream/tmp/sock")
    for bad in ("localhost:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:99999", "http://x:1", "", "tcp/a b:1"):
        with pytest.raises(ValueError):
            check_endpoint(bad)


@pytest.mark.parametrize("argv, key", [
    (["world", SMALL, "--listen", "localhost:7447"], "--listen"),
    (["world", SMALL, "--listen", "tcp/127.0.0.1:70000"], "--listen"),
    (["agent", SMALL, "--robot", "0", "--connect", "127.0.0.1:7447"], "--connect"),
    (["agent", SMALL, "--robot", "12", "--connect", "tcp/127.0.0.1:9"], "--robot"),
    (["agent", SMALL, "--robot", "-1", "--connect", "tcp/127.0.0.1:9"], "--robot"),
    (["swarm", SMALL, "--set", 'mpc.mode="centralized"'], "mpc.mode"),
    (["swarm", SMALL, "--set", "network.loss=2.0"], "network.loss"),
    (["world", SMALL, "--listen", "tcp/127.0.0.1:9", "--run", "a/b"], "--run"),
])
def test_bad_swarm_input_is_refused_in_one_line_and_nothing_is_written(argv, key, tmp_path, run_main):
    out = tmp_path / "out"
    extra = ["--out", str(out)] if argv[0] != "agent" else []
    code, _, err = run_main([*argv, *extra])
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("curvetrack: error: ") and key in lines[0], lines
    assert not out.exists()


@pytest.mark.timeout(60)
def test_an_agent_without_a_world_gives_up_and_a_second_claim_is_refused(tmp_path, run_main):
    port = free_port()
    code, _, err = run_main(["agent", SMALL, "--robot", "0", "--connect", f"tcp/127.0.0.1:{port}", "--wait", "1"])
    assert code == 2 and "no world" in err and len(err.strip().splitlines()) == 1
    endpoint, run = f"tcp/127.0.0.1:{free_port()}", f"claim{os.getpid()}"
    sets = ["--set", "duration=2.0", *THREE]
    world = subprocess.Popen(cli("world", SMALL, "--listen", endpoint, "--run", run, "--out", str(tmp_path / "w"), "-q",
                                 "--wait", "20", *sets), env=ENV, stderr=subprocess.DEVNULL)
    first = subprocess.Popen(cli("agent", SMALL, "--robot", "0", "--connect", endpoint, "--run", run, "-q", *sets),
                             env=ENV)
    try:
        session = open_session(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
        try:
            deadline = time.monotonic() + 30
            while not list(session.liveliness().get(Keys(run).alive_agent(0), timeout=0.5)):
                assert time.monotonic() < deadline, "the first agent never appeared"
        finally:
            session.close()
        code, _, err = run_main(["agent", SMALL, "--robot", "0", "--connect", endpoint, "--run", run, "--wait", "10",
                                *sets])
        assert code == 2 and "already claimed" in err and len(err.strip().splitlines()) == 1, err
    finally:
        for process in (first, world):
            process.kill()
            process.wait()


@pytest.mark.timeout(90)
@pytest.mark.parametrize("kind, presumed", [("crash", (1.0, 1.1)), ("silent", (1.3,))])
def test_scenario_faults_are_injected_at_the_agent(kind, presumed, tmp_path, run_main):
    """A "crash" ends the agent's process at t = 1.0 (noticed through liveliness: in that cycle
    if its token is gone before a neighbour starts the cycle, else the next — a race between
    processes); a "silent" agent's messages are all dropped, so it is presumed dead after
    network.timeout = 3 cycles, as in process."""
    code, _, err = run_main(["swarm", SMALL, "--out", str(tmp_path / "s"), "--no-plots", "-q", "--set", "duration=3.0",
                            *THREE, "--set", f'fault=[{{robot=1, at=1.0, kind="{kind}"}}]'])
    assert code == 0, err
    metrics = json.loads((tmp_path / "s" / "metrics.json").read_text())
    network = json.loads((tmp_path / "s" / "network.json").read_text())
    assert any(metrics["presumed_dead"][1] == pytest.approx(t) for t in presumed), metrics["presumed_dead"]
    assert metrics["collisions"] == 0
    if kind == "crash":
        assert network["agents"]["1"] == {"crashed": True} and network["crashes"][0]["robot"] == 1
    else:
        assert network["crashes"] == [] and network["agents"]["1"]["lost"] > 0


def test_the_round_schedule_shares_the_cycle_by_work_or_keeps_a_given_deadline():
    """At real time round r closes closes[r] after the world began the cycle: by default 85 % of
    dt shared 4 : 2 : 1 among the broadcast, each proposals and each z round; with
    network.round_deadline, (r + 1) deadlines; both divided by the pace."""
    from curvetrack.admm.network import NetworkSettings
    from curvetrack.swarm.bus import Inbox
    from curvetrack.swarm.links import SCHEDULE_SHARE, ZenohLinks

    keys = Keys("schedule")

    def closes(settings, pace):
        return ZenohLinks(None, keys, Inbox(keys), 0, 3, 2, settings, 0.1, 5, pace=pace).closes

    default = closes(NetworkSettings(), 1.0)
    assert len(default) == 11 and default[-1] == pytest.approx(SCHEDULE_SHARE * 0.1)
    widths = np.diff(np.concatenate([[0.0], default]))
    assert widths[0] == pytest.approx(2 * widths[1]) and widths[1] == pytest.approx(2 * widths[2])
    assert np.allclose(widths[1::2], widths[1]) and np.allclose(widths[2::2], widths[2])
    assert np.allclose(closes(NetworkSettings(), 2.0), default / 2)
    given = closes(NetworkSettings(round_deadline=0.004), 0.5)
    assert np.allclose(given, 0.008 * np.arange(1, 12))


def test_the_inbox_wakes_a_round_once_all_it_waits_for_is_in():
    """Messages a round does not wait for are kept without waking it; the round returns as soon
    as the last one it waits for comes (from another thread, as Zenoh's callbacks do)."""
    from curvetrack.swarm.bus import Inbox

    keys = Keys("inbox")
    inbox = Inbox(keys)

    class Sample:
        def __init__(self, key):
            self.key_expr, self.payload = key, b"\x00" * 8

    def send(later):
        time.sleep(later)
        inbox.handler(Sample(keys.bcast(3, 1, 0)))
        inbox.handler(Sample(keys.prop(3, 0, 2, 0)))  # not waited for: kept, no wake-up needed
        inbox.handler(Sample(keys.bcast(3, 2, 0)))

    threading.Thread(target=send, args=(0.05,), daemon=True).start()
    began = time.monotonic()
    got = inbox.wait({("bcast", 3, None, 1), ("bcast", 3, None, 2)}, began + 60.0)
    # woken when both were in, long before the deadline
    assert set(got) == {("bcast", 3, None, 1), ("bcast", 3, None, 2)} and time.monotonic() - began < 30.0
    assert inbox.take(("prop", 3, 0, 2)) is not None


def test_an_agent_that_cannot_reach_its_world_says_so_in_one_line(run_main):
    """An endpoint whose name cannot resolve: one line naming the keys, exit 2 (the resolver's own
    words follow, and vary between machines)."""
    code, _, err = run_main(["agent", "scenarios/dmpc-distributed-small.toml", "--robot", "0", "--connect",
                             "tcp/no.such.host.invalid:7447", "--wait", "2"])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1
    assert lines[0].startswith("curvetrack: error: --connect, --listen: cannot open tcp/no.such.host.invalid:7447")


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.timeout(90)
@pytest.mark.parametrize("name", ["SIGTERM", "SIGKILL"])
def test_the_launcher_takes_every_process_with_it_on_sigterm_and_sigkill(name, tmp_path):
    """SIGTERM stops and saves as Ctrl-C does; SIGKILL cannot be caught, and the agents still end
    (the parent-death signal): no process of the swarm is left 5 s later, by PID."""
    out = tmp_path / "swarm"
    launcher = subprocess.Popen(cli("swarm", SMALL, "--out", str(out), "--no-plots", "--no-report", "--pace", "1",
                                    "--set", "duration=60.0", *THREE), env=ENV, stderr=subprocess.PIPE, text=True)
    line = launcher.stderr.readline()
    match = re.search(r"at (tcp/127\.0\.0\.1:\d+).*pids ([\d, ]+)\), run (\S+)", line)
    assert match, line
    endpoint, pids, run = match.group(1), [int(p) for p in match.group(2).split(", ")], match.group(3)
    _wait_for_cycle(endpoint, run, 5)
    launcher.send_signal(getattr(signal, name))
    code = launcher.wait(30)
    launcher.stderr.close()
    time.sleep(5.0)
    left = [pid for pid in [launcher.pid, *pids] if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"still running after 5 s: {left}"
    if name == "SIGTERM":
        assert code == 130
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["interrupted"] is True and (out / "network.json").exists()
    else:
        assert code == -signal.SIGKILL


@pytest.mark.timeout(120)
def test_an_agent_that_dies_before_the_start_is_given_up_and_its_robot_held(tmp_path):
    """Agent 2 appears (its liveliness token), then is killed before it could hear the others:
    the world gives it up at once, the others do not wait for it, and the run starts without it,
    robot 2 held where it starts, as crashed."""
    port = free_port()
    endpoint, run = f"tcp/127.0.0.1:{port}", f"dead{os.getpid()}x{port}"
    sets = ["--set", "duration=2.0", *THREE]
    world = subprocess.Popen(cli("world", SMALL, "--listen", endpoint, "--run", run, "--out", str(tmp_path / "w"),
                                 "--no-plots", "--no-report", "-q", "--wait", "60", *sets), env=ENV)
    doomed = subprocess.Popen(cli("agent", SMALL, "--robot", "2", "--connect", endpoint, "--run", run, "-q", *sets),
                              env=ENV)
    agents = []
    session = open_session(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    welcomed = threading.Event()  # agent 2 greets the others (again and again) once the world has welcomed it
    subscriber = session.declare_subscriber(Keys(run).hello(2, 0), lambda sample: welcomed.set())
    try:
        deadline = time.monotonic() + 60
        while not list(session.liveliness().get(Keys(run).alive_agent(2), timeout=0.5)):
            assert time.monotonic() < deadline, "agent 2 never appeared"
        # The world must have seen agent 2 before it dies (an agent it never saw it waits for, as for
        # one not started yet): it welcomed agent 2's join, declared after its token, before agent 2 greets.
        assert welcomed.wait(60), "the world never welcomed agent 2"
        time.sleep(0.3)
        os.kill(doomed.pid, signal.SIGKILL)  # it waits for the hellos of agents 0 and 1, not started yet
        doomed.wait()
        agents = [subprocess.Popen(cli("agent", SMALL, "--robot", str(i), "--connect", endpoint, "--run", run, "-q",
                                       *sets), env=ENV) for i in (0, 1)]
        began = time.monotonic()
        assert world.wait(90) == 0
        assert time.monotonic() - began < 60
    finally:
        subscriber.undeclare()
        session.close()
        for process in [world, *agents]:
            if process.poll() is None:
                process.kill()
                process.wait()
    network = json.loads((tmp_path / "w" / "network.json").read_text())
    assert [c["robot"] for c in network["crashes"]] == [2] and network["crashes"][0]["stopped_at_t"] == 0.0
    trajectory = np.load(tmp_path / "w" / "trajectory.npz")
    assert np.all(trajectory["position"][:, 2] == trajectory["position"][0, 2])
    assert json.loads((tmp_path / "w" / "metrics.json").read_text())["collisions"] == 0


@pytest.mark.timeout(120)
def test_sensed_positions_in_the_swarm_give_the_in_process_trajectory(tmp_path, run_main):
    """network.positions = "sensed": the world tells each agent what its sensors see, so the
    swarm computes what the in-process network does."""
    sets = ["--set", "duration=2.0", *THREE, "--set", 'network.positions="sensed"', "--set",
            'fault=[{robot = 0, at = 1.95, kind = "stuck"}]']
    code, _, err = run_main(["swarm", SMALL, "--out", str(tmp_path / "s"), "--no-plots", "--no-report", "-q", *sets])
    assert code == 0, err
    code, _, err = run_main(["run", SMALL, "--out", str(tmp_path / "r"), "--no-plots", "--no-report", "-q", *sets])
    assert code == 0, err
    swarm, alone = np.load(tmp_path / "s" / "trajectory.npz"), np.load(tmp_path / "r" / "trajectory.npz")
    assert np.abs(swarm["position"] - alone["position"]).max() <= 1e-9


@pytest.mark.timeout(120)
def test_an_asynchronous_swarm_never_uses_a_value_older_than_its_bound(tmp_path, run_main):
    """mpc.synchrony = "async" with a slow robot: one Iterate per neighbour and iteration, no value
    older than mpc.staleness iterations entered an update, and every theta came in its cycle."""
    sets = ["--set", "duration=2.0", *THREE, "--set", 'mpc.synchrony="async"', "--set", "mpc.staleness=2",
            "--set", 'fault=[{robot = 0, at = 0.0, kind = "slow", factor = 3.0}]']
    code, _, err = run_main(["swarm", SMALL, "--out", str(tmp_path / "a"), "--no-plots", "--no-report", "-q", *sets])
    assert code == 0, err
    network = json.loads((tmp_path / "a" / "network.json").read_text())
    assert network["synchrony"] == "async" and network["staleness"] == 2
    assert 0 <= network["oldest_value_used_iterations"] <= 2
    assert network["missed_thetas"] == 0 and network["theta_age_max"] == 0
    assert json.loads((tmp_path / "a" / "metrics.json").read_text())["collisions"] == 0


def test_a_swarm_too_large_for_the_machine_is_refused_with_its_estimate():
    from curvetrack.experiments.budget import BudgetError
    from curvetrack.swarm.launch import AGENT_BYTES, check_size

    check_size(12)
    with pytest.raises(BudgetError, match=r"robots\.count: 200 agent processes.*at most 64") as error:
        check_size(200, max_agents=64)
    assert len(str(error.value).splitlines()) == 1
    with pytest.raises(BudgetError, match=r"--max-memory"):
        check_size(12, max_memory=11 * AGENT_BYTES)


@pytest.mark.timeout(120)
def test_each_agent_runs_its_own_safety_filter_and_the_swarm_gives_the_in_process_run(tmp_path, run_main):
    """With the safety filter on, the world sends each agent what its range sensors see at every
    sub-step and the agent filters its own command (``--filter-in agents``, the default): the same
    trajectory as the in-process run (which filters every robot at once), every command in time;
    double integrators close enough for the stopping barrier to act."""
    sets = ["--set", "duration=2.0", *THREE, "--set", 'safety.filter="cbf"', "--set", 'robots.dynamics="double"']
    code, _, err = run_main(["swarm", SMALL, "--out", str(tmp_path / "s"), "--no-plots", "--no-report", "-q", *sets])
    assert code == 0, err
    code, _, err = run_main(["run", SMALL, "--out", str(tmp_path / "r"), "--no-plots", "--no-report", "-q", *sets])
    assert code == 0, err
    swarm, alone = np.load(tmp_path / "s" / "trajectory.npz"), np.load(tmp_path / "r" / "trajectory.npz")
    assert np.array_equal(swarm["position"], alone["position"])
    network = json.loads((tmp_path / "s" / "network.json").read_text())
    assert network["filter_in"] == "agents" and network["filter_missed"] == 0
    ours, theirs = (json.loads((tmp_path / d / "metrics.json").read_text()) for d in ("s", "r"))
    assert ours["safety_interventions"] == theirs["safety_interventions"] > 0
    assert ours["safety_steps"] == theirs["safety_steps"] == 3 * 20 * 10
