"""Robot i's agent in its own process: a one-robot :class:`~curvetrack.dmpc.controller.DmpcController`
(the B = 1 use of the agent steps the simulator runs for all robots at once) whose messages go
over Zenoh (:class:`~curvetrack.swarm.links.ZenohLinks`).

It joins the world (a :class:`~curvetrack.swarm.messages.Join`, answered with a ``Welcome``: a
world of another message version is refused here, and refuses this agent there), says hello to
every other agent until each has answered, then each cycle waits for its measured state from the
world, runs one MPC cycle with its neighbours and sends its :class:`~curvetrack.swarm.messages.Theta`
with the cycle's record. With the safety filter on, a thread answers the world's
:class:`~curvetrack.swarm.messages.Sense` of each sub-step with the agent's own filtered
:class:`~curvetrack.swarm.messages.Command` (:meth:`Agent.serve_filter`). A ``"crash"`` fault ends
the process at its time, as a crash would: its liveliness token goes.

``python -m curvetrack.swarm.agent`` reads an agent's spec (JSON: the validated scenario and the
options of :func:`run_agent`) on its standard input; with a list of ``robots`` it imports once and
forks one agent per robot (:func:`serve`): how ``curvetrack swarm`` starts its agents. Every
agent ends with its launcher, however the launcher ends (Linux's parent-death signal).
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from typing import Callable, Optional

from curvetrack.swarm import SwarmError, check_swarm
from curvetrack.swarm.bus import EndpointError, Inbox, Keys, Liveliness, check_endpoint, claimed, open_session, put
from curvetrack.swarm.messages import Command, Hello, Join, MessageError, State, Theta, Welcome, decode

__all__ = ["AgentError", "run_agent", "main"]


class AgentError(SwarmError):
    """A one-line refusal of the agent (exit 2)."""


def process_age_s() -> Optional[float]:
    """Wall seconds since this process was created (Linux ``/proc``; None elsewhere)."""
    try:
        with open("/proc/self/stat") as stat, open("/proc/uptime") as uptime:
            started = int(stat.read().rsplit(")", 1)[1].split()[19]) / os.sysconf("SC_CLK_TCK")
            return float(uptime.read().split()[0]) - started
    except (OSError, ValueError, IndexError):  # pragma: no cover - not Linux
        return None


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds (user + system) of this process's threads, summed by thread name (Linux
    ``/proc``: Zenoh names its runtime's threads ``rx-0``, ``tx-0``, ...; empty elsewhere)."""
    out: dict[str, float] = {}
    tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:  # pragma: no cover - not Linux
        return out
    for task in tasks:
        try:
            with open(f"/proc/self/task/{task}/stat") as stat:
                text = stat.read()
        except OSError:
            continue
        name = text[text.index("(") + 1: text.rindex(")")]
        fields = text.rsplit(")", 1)[1].split()
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / tick
    return out


class CpuClock:
    """Where an agent's CPU goes: the process (every thread: Python's and Zenoh's), the main
    thread (the cycle's Python and the solves) and the solves alone, over the cycles; and the
    start-up (process creation to the first cycle: wall and CPU)."""

    def __init__(self):
        self.process = self.thread = None
        self.startup_wall_s = self.startup_cpu_s = None

    def start(self) -> None:
        self.process, self.thread = time.process_time(), time.thread_time()
        self.startup_wall_s, self.startup_cpu_s = process_age_s(), self.process
        self.threads = thread_cpu_s()

    def report(self, cycles: int, solve_s: float) -> dict:
        if self.process is None or cycles <= 0:
            return {}
        per = lambda seconds: 1e3 * seconds / cycles  # noqa: E731
        return {"cycles": cycles, "process_ms_per_cycle": per(time.process_time() - self.process),
                "main_thread_ms_per_cycle": per(time.thread_time() - self.thread),
                "solve_ms_per_cycle": per(solve_s), "startup_wall_s": self.startup_wall_s,
                "threads_ms_per_cycle": {name: per(seconds - self.threads.get(name, 0.0))
                                         for name, seconds in sorted(thread_cpu_s().items())},
                "startup_cpu_s": self.startup_cpu_s}


class Agent:
    """Robot ``robot``'s agent of a run (see the module docstring), connected at construction."""

    def __init__(self, settings, robot: int, connect: str, run: str, pace: float, wait: float, round_wait: float,
                 listen: Optional[str], echo: Callable[[str], None]):
        count = settings.robots.count
        if not 0 <= robot < count:
            raise AgentError(f"--robot: {robot} does not exist (robots 0..{count - 1})")
        check_swarm(settings)
        try:
            check_endpoint(connect, "--connect")
            host = connect.split("/", 1)[1].rsplit(":", 1)[0] if connect.startswith(("tcp/", "udp/")) else "127.0.0.1"
            listen = check_endpoint(listen, "--listen") if listen else f"tcp/{host}:0"
            self.keys = Keys(run)
        except EndpointError as error:
            raise AgentError(str(error)) from None
        self.settings, self.robot, self.count, self.run, self.echo = settings, robot, count, run, echo
        self.pace, self.wait, self.round_wait, self.connect = pace, wait, round_wait, connect
        try:
            self.session = open_session(listen=[listen], connect=[connect])
        except Exception as error:  # zenoh.ZError: an endpoint that cannot be resolved or bound
            reason = str(error).split(" at /", 1)[0].splitlines()[0]
            raise AgentError(f"--connect, --listen: cannot open {connect} (listening on {listen}): {reason}") from None
        self.inbox = Inbox(self.keys)
        self.world_alive = [True]
        self.held: list = []

    def enter(self) -> None:
        """Wait for the world, claim the robot, join the world; then build the controller."""
        from curvetrack.dmpc import DmpcController, compose
        from curvetrack.swarm.links import ZenohLinks

        import zenoh

        keys, deadline = self.keys, time.monotonic() + self.wait
        while not claimed(self.session, keys.alive_world(), timeout=0.3):
            if time.monotonic() > deadline:
                raise AgentError(f"--connect: no world of run {self.run!r} at {self.connect} after {self.wait:g} s")
            time.sleep(0.1)
        self.agents = Liveliness(self.session, f"{keys.root}/alive/agent", self.inbox.notify)
        time.sleep(0.5)  # the tokens already declared arrive as the subscriber's history
        if self.robot in self.agents() or claimed(self.session, keys.alive_agent(self.robot)):
            raise AgentError(f"--robot: robot {self.robot} is already claimed by another agent of run {self.run!r}")

        def on_world(sample) -> None:
            self.world_alive[0] = sample.kind == zenoh.SampleKind.PUT
            self.inbox.notify()

        self.held = [self.session.liveliness().declare_subscriber(keys.alive_world(), on_world, history=True)]
        self.held += [self.session.declare_subscriber(key, self.inbox.handler) for key in keys.to_agent(self.robot)]
        self.held.append(self.session.liveliness().declare_token(keys.alive_agent(self.robot)))  # held while running
        self._join(deadline)
        blocks, mpc = compose(self.settings), self.settings.mpc
        self.links = ZenohLinks(self.session, keys, self.inbox, self.robot, self.count, blocks.plant.state_dim,
                                self.settings.network, mpc.dt, mpc.admm_iterations, self.settings.fault,
                                self.settings.seed, self.pace, self.round_wait, self.agents, mpc.synchrony,
                                mpc.staleness)
        self.controller = DmpcController.from_blocks(blocks, links=self.links)
        self.safety = blocks.safety
        if self.safety is not None:
            self.serve_filter()
        self.budget = self.controller.strategy.time_budget  # the scenario's own (mpc.time_budget), if any
        self.echo(f"agent {self.robot}: ready ({len(self.controller.strategy.local_problems)} local problems built)")

    def serve_filter(self) -> None:
        """Answer each sub-step's :class:`~curvetrack.swarm.messages.Sense` with this robot's
        filtered command, on a thread of its own (the law and the filter run beside the MPC, as
        a robot's inner loop does): the filter of the scenario, on what its sensors see, this
        robot's row."""
        import queue

        import numpy as np

        pending: queue.SimpleQueue = queue.SimpleQueue()

        def arrived(sample) -> None:  # Zenoh's thread: hand over, compute on ours
            payload = sample.payload.to_bytes() if hasattr(sample.payload, "to_bytes") else sample.payload
            pending.put((str(sample.key_expr), bytes(payload)))

        def answer() -> None:
            while not self.inbox.stopped and self.world_alive[0]:
                try:
                    key, payload = pending.get(timeout=0.2)
                except queue.Empty:
                    continue
                parsed = self.keys.parse(key)
                try:
                    sense = decode(payload)
                except MessageError as error:
                    self.echo(f"agent {self.robot}: {error}")
                    continue
                commands = np.zeros_like(sense.points)
                commands[0] = sense.wanted
                result = self.safety(sense.points, commands, sense.velocities, step=sense.step, t=sense.t)
                put(self.session, self.keys.command(parsed[1], parsed[2], self.robot),
                    Command(result.command[0], int(result.status[0]), int(result.counts[0])))

        self.held.append(self.session.declare_subscriber(f"{self.keys.root}/k/*/sense/*/{self.robot}", arrived))
        threading.Thread(target=answer, name="safety-filter", daemon=True).start()

    def _join(self, deadline: float) -> None:
        """Join the world until it welcomes this agent (its version checked both ways)."""
        wanted = {("welcome", None, None, self.robot)}
        while True:
            put(self.session, self.keys.join(self.robot), Join(self.robot))
            got = self.inbox.wait(wanted, time.monotonic() + 0.1, also=lambda: not self.world_alive[0])
            if got:
                decode(got[("welcome", None, None, self.robot)])  # a world of another version: MessageError
                return
            if time.monotonic() > deadline or not self.world_alive[0]:
                raise AgentError(f"--wait: the world of run {self.run!r} did not welcome agent {self.robot} in "
                                 f"{self.wait:g} s")

    def handshake(self) -> threading.Event:
        """Say hello to every other agent until the run starts (its first state), and declare the
        ready token once a hello has come from each: then every directed link is up (peers find
        each other through the world, and a message sent before its link exists is lost)."""
        started = threading.Event()
        ready = Liveliness(self.session, f"{self.keys.root}/alive/ready")  # those that heard everyone, this one too
        self.held.append(ready)

        def greet() -> None:  # until each other agent is ready (it has heard this one): 40 agents, 1560 links
            while not started.is_set() and not self.inbox.stopped:
                done = ready()
                for other in range(self.count):
                    if other != self.robot and other not in done:
                        put(self.session, self.keys.hello(self.robot, other), Hello())
                started.wait(0.05)

        threading.Thread(target=greet, daemon=True).start()
        given_up = Liveliness(self.session, f"{self.keys.root}/alive/dead")  # agents the world gave up on
        self.held.append(given_up)
        deadline = time.monotonic() + self.wait
        while not (set(range(self.count)) - {self.robot} - given_up()) <= set(self.inbox.hellos):
            if self.inbox.peek(("state", 0, None, self.robot)):
                break  # the world started the run without waiting for this agent's ready token
            if time.monotonic() > deadline or not self.world_alive[0] or self.inbox.stopped:
                started.set()
                raise AgentError(f"--wait: agent {self.robot} heard {len(self.inbox.hellos)} of the {self.count - 1} "
                                 f"other agents in {self.wait:g} s")
            time.sleep(0.02)
        for payload in list(self.inbox.hellos.values()):
            decode(payload)  # an agent of another version: MessageError
        self.held.append(self.session.liveliness().declare_token(self.keys.ready(self.robot)))
        self.echo(f"agent {self.robot}: hears every other agent")
        return started

    def next_state(self, k: int) -> Optional[tuple[int, State]]:
        """The world's state for cycle k (or a later one, if this agent fell behind): (its cycle,
        the state), or None when the run is over."""
        key = ("state", k, None, self.robot)
        got = self.inbox.wait({key}, time.monotonic() + 3600.0, also=lambda: not self.world_alive[0])
        if self.inbox.stopped or not got:
            if not self.world_alive[0] and not self.inbox.stopped:
                raise AgentError(f"the world of run {self.run!r} is gone (its liveliness token went) before cycle {k}; "
                                 "this agent stops")
            return None
        newest, payload = k, got[key]
        while (later := self.inbox.take(("state", newest + 1, None, self.robot))) is not None:
            newest, payload = newest + 1, later
        # the rounds' schedule runs on the world's cycle: it began state.since_cycle_start s before
        # the state was sent (taken as received when it came: on one host the message takes ~0.3 ms)
        state = decode(payload)
        self.links.cycle, self.links.cycle_start = newest, self.inbox.arrival(("state", newest, None, self.robot)) \
            - state.since_cycle_start
        self.links.reach = state.reach
        self.links.sensed = (state.sensed, state.stopped, state.sensed_states)
        return newest, state

    def cycle(self, k: int, state: State) -> None:
        """One MPC cycle on the world's state; the theta and the cycle's record to the world."""
        controller, log_size, fallbacks = self.controller, len(self.controller.log.cycle), self.controller.fallbacks
        d = controller.plant.state_dim
        left = self.links.time_left()
        if left is not None:  # asynchronous at real time: no iteration is started that would end past the share
            controller.strategy.time_budget = min(self.budget or float("inf"), max(left, 1e-6))
        theta = controller.step(state.state[None, :3] if d == 3 else state.state[None, :2],
                                state.state[None, 2:4] if d == 4 else None)
        stats = self.links.stats
        put(self.session, self.keys.theta(k, self.robot),
            Theta(theta[0], int(controller.last_counts[0]), controller.fallbacks - fallbacks, stats.sent_cycle,
                  stats.lost_cycle, controller.cycle_times_s[-1], controller.log.time[log_size:],
                  controller.log.success[log_size:]))

    def live(self) -> dict:
        """Cycle until the world stops the run (or this robot crashes); the agent's report."""
        from curvetrack.admm.network import FaultSchedule

        started, faults, k = self.handshake(), FaultSchedule(self.settings.fault, self.count), 0
        cpu = CpuClock()
        while (arrived := self.next_state(k)) is not None:
            if not started.is_set():
                started.set()  # the run is on: no more hellos
                cpu.start()
            k, state = arrived
            if faults.active("crash", k * self.settings.mpc.dt)[self.robot]:
                self.echo(f"agent {self.robot}: crashed (fault) at t = {k * self.settings.mpc.dt:g} s")
                os._exit(0)  # as a crash: no goodbye, the liveliness token goes with the process
            self.cycle(k, state)
            k += 1
        started.set()
        report = {**self.links.stats.report(), "cycles": self.controller.cycle,
                  "cpu": cpu.report(self.controller.cycle, sum(self.controller.log.time))}
        self.session.put(self.keys.report(self.robot), json.dumps(report).encode())
        time.sleep(0.05)  # let the report leave before the session closes
        return report


def run_agent(settings, robot: int, connect: str, run: str, pace: float = 0.0, wait: float = 30.0,
              round_wait: float = 2.0, listen: Optional[str] = None, echo: Callable[[str], None] = lambda _: None) -> dict:
    """Run robot ``robot``'s agent of a validated ``kind = "dmpc"`` scenario until the world stops
    the run; returns its report (:class:`~curvetrack.swarm.links.LinkStats`). Refuses
    (:class:`AgentError`) a robot that does not exist, one already claimed by a live agent, a
    world that does not appear within ``wait`` seconds, a world or agent of another message
    version."""
    agent = Agent(settings, robot, connect, run, pace, wait, round_wait, listen, echo)
    try:
        agent.enter()
        return agent.live()
    except MessageError as error:
        raise AgentError(f"agent {robot}: {error}") from None
    finally:
        agent.session.close()


def _die_with(parent: Optional[int]) -> None:
    """End this process when the launcher ``parent`` ends, however it ends (SIGKILL included):
    Linux's parent-death signal, SIGTERM; and at once if the launcher is already gone."""
    if parent is None:
        return
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != parent:  # the launcher died before the signal was armed
        os._exit(0)


def _run_one(settings, spec: dict, robot: int) -> int:
    try:
        run_agent(settings, robot, spec["connect"], spec["run"], spec["pace"], spec["wait"])
    except SwarmError as error:
        print(f"curvetrack agent: error: {error}", file=sys.stderr, flush=True)
        return 2
    return 0


def serve(spec: dict) -> None:
    """The agents of ``spec["robots"]`` from one process that imports and validates once, then
    forks one agent per robot (each a process of its own, sharing the imported code with the
    others until it writes to it): prints their PIDs (a JSON list, one line) and waits for them.
    Each ends with this process, and this process with the launcher (:func:`_die_with`)."""
    from curvetrack.scenario.load import validate
    import curvetrack.dmpc  # noqa: F401 - what every agent needs, imported before the fork
    import curvetrack.swarm.links  # noqa: F401
    import zenoh  # noqa: F401 - imported only: its runtime starts with a session, after the fork
    from curvetrack.starts import load_kd_tree

    load_kd_tree()  # what every agent's controller loads: once, before the fork

    if not hasattr(os, "fork"):  # pragma: no cover - no fork here (Windows): one interpreter per agent
        import subprocess

        single = {key: value for key, value in spec.items() if key not in ("robots", "zygote")}
        children = []
        for robot in spec["robots"]:
            child = subprocess.Popen([sys.executable, "-m", "curvetrack.swarm.agent"], stdin=subprocess.PIPE)
            child.stdin.write(json.dumps({**single, "robot": robot, "parent": os.getpid()}).encode())
            child.stdin.close()
            children.append(child)
        print(json.dumps([child.pid for child in children]), flush=True)
        for child in children:
            child.wait()
        return
    settings = validate(spec["scenario"])
    pids = []
    for robot in spec["robots"]:
        pid = os.fork()
        if pid == 0:  # the agent
            code = 1
            try:
                _die_with(spec.get("zygote"))
                # standard output is the launcher's pipe for the PIDs, read once: not for the agents
                # (CURVETRACK_DEBUG's lines go to standard error)
                os.dup2(2 if os.environ.get("CURVETRACK_DEBUG") else os.open(os.devnull, os.O_WRONLY), 1)
                code = _run_one(settings, spec, robot)
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        pids.append(pid)
    print(json.dumps(pids), flush=True)
    for _ in pids:
        try:
            os.wait()
        except ChildProcessError:  # pragma: no cover
            break


def main() -> None:
    """``python -m curvetrack.swarm.agent``: one agent from its spec on standard input (JSON:
    ``scenario`` (validated settings), ``robot``, ``connect``, ``run``, ``pace``, ``wait``), or
    with ``robots`` (a list) every one of them from one process (:func:`serve`: how
    ``curvetrack swarm`` starts its agents); a refusal is one line on stderr and exit 2."""
    from curvetrack.scenario.load import validate

    spec = json.loads(sys.stdin.read())
    _die_with(spec.get("parent"))
    if "robots" in spec:
        serve({**spec, "zygote": os.getpid()})
        return
    sys.exit(_run_one(validate(spec["scenario"]), spec, spec["robot"]))


if __name__ == "__main__":  # pragma: no cover
    main()
