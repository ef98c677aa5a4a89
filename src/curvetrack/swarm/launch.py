"""``curvetrack swarm``: this process is the world, listening on a loopback port free at the
start, and one agent process per robot is started on this host: one process (``python -m
curvetrack.swarm.agent``, the spec — the validated scenario and its options — as JSON on its
standard input: no command line is parsed again) imports once and forks the agents. Every agent
connects to the world and listens on a loopback port of its own, so that agents talk to each
other directly. A swarm the machine cannot hold is refused first (:func:`check_size`).

Ctrl-C or SIGTERM stops the world, which saves the finished cycles (``"interrupted": true``) and
tells the agents to stop; whatever is still running 2 s later is ended. On SIGKILL the agents end
by the parent-death signal. No process is left behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Callable, Optional

from curvetrack.swarm.bus import free_port
from curvetrack.swarm.world import World, WorldError, run_name

__all__ = ["Swarm", "ZENOH_RUNTIME", "AGENT_BYTES", "AGENTS_PER_CORE", "check_size"]

AGENT_BYTES = 30 * 2**20  # one agent process, forked from one that imported (measured: 25 MB proportional set size, 12 agents, fast)
AGENTS_PER_CORE = 32  # beyond, the agents only wait for each other (40 on two cores: docs/explanation/swarm.md)

ZENOH_RUNTIME = ("(app: (worker_threads: 1), acc: (worker_threads: 1), tx: (worker_threads: 1), "
                 "rx: (worker_threads: 1), net: (worker_threads: 1))")


def check_size(count: int, max_memory: Optional[float] = None, max_agents: Optional[int] = None) -> None:
    """:class:`~curvetrack.experiments.budget.BudgetError` (one line, the estimate) for a swarm
    this machine cannot hold: more agent processes than ``max_agents`` (default
    :data:`AGENTS_PER_CORE` per core), or more memory (:data:`AGENT_BYTES` per process) than
    ``max_memory`` (default: 3/4 of what is available). The world's own run is estimated as any
    run's is (:mod:`curvetrack.experiments.budget`)."""
    from curvetrack.experiments.budget import BudgetError, default_max_memory, format_size

    cores = os.cpu_count() or 1
    allowed = AGENTS_PER_CORE * cores if max_agents is None else int(max_agents)
    need = count * AGENT_BYTES
    estimate = f"{count} agent processes, about {format_size(need)} of memory ({format_size(AGENT_BYTES)} each)"
    if count > allowed:
        rule = (f"at most {allowed} here: {AGENTS_PER_CORE} per core on {cores} cores; --max-agents raises it"
                if max_agents is None else f"at most {allowed}: --max-agents")
        raise BudgetError(f"robots.count: {estimate}: more processes than this machine runs at once ({rule})")
    limit = default_max_memory() if max_memory is None else max_memory
    if need > limit:
        raise BudgetError(f"robots.count: {estimate}, over the limit of {format_size(limit)} (--max-memory)")


class Swarm(World):
    """A :class:`~curvetrack.swarm.world.World` on a free loopback port that starts an agent
    process per robot once it listens, and ends them after the run."""

    def __init__(self, settings, stem: str, pace: float = 0.0, wait: float = 120.0,
                 echo: Callable[[str], None] = lambda _: None, max_memory: Optional[float] = None,
                 max_agents: Optional[int] = None, filter_in: str = "agents"):
        check_size(settings.robots.count, max_memory, max_agents)
        super().__init__(settings, f"tcp/127.0.0.1:{free_port()}", run_name(stem), pace, wait, echo, filter_in=filter_in)
        self.settings, self.processes, self.interrupted = settings, [], False
        self.agent_pids: list[int] = []

    def started_agents(self) -> None:
        environment = dict(os.environ, CURVETRACK_THREADS="1", OPENBLAS_NUM_THREADS="1")  # the processes share the cores
        # one thread per Zenoh runtime pool: 13 processes on two cores wait less for each other this way
        # (measured: median cycle latency 58 against 65 ms, 12 agents, three runs each)
        environment.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        spec = {"scenario": self.settings.model_dump(mode="json"), "robots": list(range(self.settings.robots.count)),
                "connect": self.listen, "run": self.run, "pace": self.pace, "wait": self.wait, "parent": os.getpid()}
        # one process imports once and forks the agents (docs/explanation/swarm.md: start-up)
        process = subprocess.Popen([sys.executable, "-m", "curvetrack.swarm.agent"], stdin=subprocess.PIPE,
                                   stdout=subprocess.PIPE, env=environment, start_new_session=True)
        process.stdin.write(json.dumps(spec).encode())
        process.stdin.close()
        self.processes.append(process)
        line = process.stdout.readline()
        try:
            self.agent_pids = [int(pid) for pid in json.loads(line)]
        except (ValueError, TypeError):
            raise WorldError("swarm: the agents' process ended before it started them") from None
        self.echo(f"curvetrack swarm: world (pid {os.getpid()}) at {self.listen}, {len(self.agent_pids)} agents (pids "
                  f"{', '.join(map(str, self.agent_pids))}), run {self.run}")

    def exited(self) -> set[int]:
        return {robot for robot, pid in enumerate(self.agent_pids) if not _running(pid)}

    def simulate(self, settings, config, progress=None, should_stop=None):
        try:
            return super().simulate(settings, config, progress, should_stop)
        except KeyboardInterrupt:
            self.interrupted = True
            raise
        finally:
            _stop(self.processes, interrupted=self.interrupted or bool(should_stop and should_stop()))


def _running(pid: int) -> bool:
    """Is process ``pid`` running (not gone, not a zombie)?"""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        try:
            os.kill(pid, 0)
        except OSError:
            return False
        return not os.path.isdir("/proc")  # no /proc: the signal test is all there is


def _stop(processes: list[subprocess.Popen], interrupted: bool, grace: float = 2.0) -> None:
    """Wait up to ``grace`` s (interrupted) or 10 s for the agents to leave, then end what is left."""
    deadline = time.monotonic() + (grace if interrupted else 10.0)
    for process in processes:
        try:
            process.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for process in processes:
        if process.poll() is None:
            process.terminate()
    for process in processes:
        try:
            process.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
