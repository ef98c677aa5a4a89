"""``curvetrack swarm``: one world and one agent process per robot, started on this host and
waited for. The world listens on a loopback port free at the start; every agent connects to it
(and listens on a loopback port of its own, so that agents talk to each other directly).

Ctrl-C stops the world, which saves the finished cycles (``"interrupted": true``) and tells
the agents to stop; whatever is still running 2 s later is killed. No process is left behind.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from curvetrack.swarm.bus import free_port

__all__ = ["run_swarm", "run_name", "ZENOH_RUNTIME"]

ZENOH_RUNTIME = ("(app: (worker_threads: 1), acc: (worker_threads: 1), tx: (worker_threads: 1), "
                 "rx: (worker_threads: 1), net: (worker_threads: 1))")


def run_name(stem: str, unique: bool = True) -> str:
    """A run name (key expressions) from a scenario's name: letters, digits, '-', '_'."""
    base = "".join(c if c.isalnum() or c in "-_" else "-" for c in stem)[:40] or "run"
    return f"{base}-{secrets.token_hex(3)}" if unique else base


def _command(*arguments: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])", *arguments]


def run_swarm(scenario: Path, sets: list[str], out: str, count: int, pace: float, plots: bool = True,
              quiet: bool = False, wait: float = 120.0, echo: Callable[[str], None] = print, report: bool = True) -> int:
    """Start the world and ``count`` agents for ``scenario`` (with ``sets``), wait for them; the
    world's exit status (130 if interrupted)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = run_name(scenario.stem)
    overrides = [item for value in sets for item in ("--set", value)]
    environment = dict(os.environ, CURVETRACK_THREADS="1")  # the processes share the cores
    # one thread per Zenoh runtime pool: 13 processes on two cores wait less for each other this way
    # (measured: median cycle latency 58 against 65 ms, 12 agents, three runs each)
    environment.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIME)
    world = subprocess.Popen(_command("world", str(scenario), "--listen", endpoint, "--run", run, "--out", out,
                                      "--pace", repr(pace), "--wait", repr(wait), *overrides,
                                      *([] if plots else ["--no-plots"]), *([] if report else ["--no-report"]),
                                      *(["-q"] if quiet else [])),
                             env=environment, start_new_session=True)
    agents = [subprocess.Popen(_command("agent", str(scenario), "--robot", str(i), "--connect", endpoint, "--run", run,
                                        "--pace", repr(pace), "--wait", repr(wait), "-q", *overrides),
                               env=environment, start_new_session=True,
                               stdout=None if os.environ.get("CURVETRACK_DEBUG") else subprocess.DEVNULL)
              for i in range(count)]
    processes = [world, *agents]
    if not quiet:
        echo(f"curvetrack swarm: world (pid {world.pid}) at {endpoint}, {count} agents (pids "
             f"{', '.join(str(a.pid) for a in agents)}), run {run}")
    interrupted = False
    try:
        while world.poll() is None:
            time.sleep(0.1)
    except KeyboardInterrupt:
        interrupted = True
        world.send_signal(signal.SIGINT)  # it saves the finished cycles and tells the agents to stop
    finally:
        _stop(processes, interrupted)
    return 130 if interrupted else world.returncode


def _stop(processes: list[subprocess.Popen], interrupted: bool, grace: float = 2.0) -> None:
    """Wait up to ``grace`` s (the world saving, the agents leaving), then end what is left."""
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
