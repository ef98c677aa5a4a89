"""``curvetrack swarm``: this process is the world, listening on a loopback port free at the
start, and one agent process per robot is started on this host (``python -m
curvetrack.swarm.agent``, its spec — the validated scenario and its options — as JSON on its
standard input: no command line is parsed again). Every agent connects to the world and listens
on a loopback port of its own, so that agents talk to each other directly.

Ctrl-C stops the world, which saves the finished cycles (``"interrupted": true``) and tells
the agents to stop; whatever is still running 2 s later is ended. No process is left behind.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from typing import Callable

from curvetrack.swarm.bus import free_port
from curvetrack.swarm.world import World, run_name

__all__ = ["Swarm", "ZENOH_RUNTIME"]

ZENOH_RUNTIME = ("(app: (worker_threads: 1), acc: (worker_threads: 1), tx: (worker_threads: 1), "
                 "rx: (worker_threads: 1), net: (worker_threads: 1))")


class Swarm(World):
    """A :class:`~curvetrack.swarm.world.World` on a free loopback port that starts an agent
    process per robot once it listens, and ends them after the run."""

    def __init__(self, settings, stem: str, pace: float = 0.0, wait: float = 120.0,
                 echo: Callable[[str], None] = lambda _: None):
        super().__init__(settings, f"tcp/127.0.0.1:{free_port()}", run_name(stem), pace, wait, echo)
        self.settings, self.processes, self.interrupted = settings, [], False

    def started_agents(self) -> None:
        environment = dict(os.environ, CURVETRACK_THREADS="1")  # the processes share the cores
        # one thread per Zenoh runtime pool: 13 processes on two cores wait less for each other this way
        # (measured: median cycle latency 58 against 65 ms, 12 agents, three runs each)
        environment.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
        scenario = self.settings.model_dump(mode="json")
        for robot in range(self.settings.robots.count):
            spec = {"scenario": scenario, "robot": robot, "connect": self.listen, "run": self.run, "pace": self.pace,
                    "wait": self.wait}
            process = subprocess.Popen([sys.executable, "-m", "curvetrack.swarm.agent"], stdin=subprocess.PIPE,
                                       env=environment, start_new_session=True,
                                       stdout=None if os.environ.get("CURVETRACK_DEBUG") else subprocess.DEVNULL)
            process.stdin.write(json.dumps(spec).encode())
            process.stdin.close()
            self.processes.append(process)
        self.echo(f"curvetrack swarm: world (pid {os.getpid()}) at {self.listen}, {len(self.processes)} agents (pids "
                  f"{', '.join(str(p.pid) for p in self.processes)}), run {self.run}")

    def simulate(self, settings, config, progress=None, should_stop=None):
        try:
            return super().simulate(settings, config, progress, should_stop)
        except KeyboardInterrupt:
            self.interrupted = True
            raise
        finally:
            _stop(self.processes, interrupted=self.interrupted or bool(should_stop and should_stop()))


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
