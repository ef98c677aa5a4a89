"""The swarm's figures in docs/explanation/swarm.md, reproduced: 12 robots on the small curve.

    python benchmarks/swarm_checks.py [--skip-loss]

1. ``--pace 0``, 10 s, no loss: the swarm's trajectory and theta against ``curvetrack run``.
2. ``kill -9`` of agent 3 when the world publishes cycle 50 (t = 5 s), 10 s: how long after
   the kill the world saw its liveliness token go, when its robot stopped, collisions.
3. ``network.loss = 0.2``, 40 s, ``--pace 0``: W(t_f), collisions and closest distance, swarm
   and in process.
4. Zenoh on loopback: the round trip of a 32-byte express message between two processes.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from curvetrack.swarm.bus import Keys, free_port, open_session
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

SMALL = "dmpc-distributed-small"
FAST = ["--set", 'mpc.solver="fast"']


def cli(*arguments: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])", *arguments]


def run(*arguments: str) -> None:
    subprocess.run(cli(*arguments), check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def same_result(out: Path) -> str:
    sets = ["--set", "duration=10.0", *FAST]
    run("swarm", SMALL, "--out", str(out / "swarm"), "--no-plots", "-q", *sets)
    run("run", SMALL, "--out", str(out / "run"), "--no-plots", "-q", *sets)
    a, b = np.load(out / "swarm" / "trajectory.npz"), np.load(out / "run" / "trajectory.npz")
    return (f"same result: max |position difference| {np.abs(a['position'] - b['position']).max():.3g} m, "
            f"max |theta difference| {np.abs(a['theta'] - b['theta']).max():.3g}")


def killed(out: Path) -> str:
    endpoint, run_name = f"tcp/127.0.0.1:{free_port()}", f"bench{os.getpid()}"
    sets = ["--set", "duration=10.0", *FAST]
    environment = dict(os.environ, CURVETRACK_THREADS="1")
    world = subprocess.Popen(cli("world", SMALL, "--listen", endpoint, "--run", run_name, "--out", str(out / "kill"),
                                 "--no-plots", "-q", *sets), env=environment, stdout=subprocess.DEVNULL)
    agents = [subprocess.Popen(cli("agent", SMALL, "--robot", str(i), "--connect", endpoint, "--run", run_name, "-q",
                                   *sets), env=environment) for i in range(12)]
    session = open_session(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    seen, keys = threading.Event(), Keys(run_name)
    subscriber = session.declare_subscriber(f"{keys.root}/k/50/state/*", lambda sample: seen.set())  # noqa: F841
    try:
        if not seen.wait(300):
            raise SystemExit("cycle 50 never came")
        killed_at = time.time()
        os.kill(agents[3].pid, signal.SIGKILL)
        world.wait(300)
        for agent in agents:
            agent.wait(30)
    finally:
        session.close()
        for process in [world, *agents]:
            if process.poll() is None:
                process.kill()
    network = json.loads((out / "kill" / "network.json").read_text())
    metrics = json.loads((out / "kill" / "metrics.json").read_text())
    (crash,) = network["crashes"]
    return (f"kill -9 of agent 3: noticed {1e3 * (crash['noticed_unix_s'] - killed_at):.0f} ms after the kill, robot "
            f"stopped at t = {crash['stopped_at_t']:.1f} s, presumed dead at {metrics['presumed_dead'][3]} s, "
            f"collisions {metrics['collisions']}")


def loss(out: Path) -> str:
    sets = ["--set", "network.loss=0.2", *FAST]
    run("swarm", SMALL, "--out", str(out / "loss-swarm"), "--no-plots", "-q", *sets)
    run("run", SMALL, "--out", str(out / "loss-run"), "--no-plots", "-q", *sets)
    lines = []
    for label in ("swarm", "run"):
        m = json.loads((out / f"loss-{label}" / "metrics.json").read_text())
        lines.append(f"{label}: W(t_f) {m['W_final']:.4g}, collisions {m['collisions']}, closest "
                     f"{m['min_pair_distance']:.3f} m, messages lost {m['messages_lost'] / m['messages_sent']:.1%}")
    return "loss 0.2, 40 s: " + "; ".join(lines)


PING = """
import sys, threading, time

from curvetrack.swarm.bus import BLOCK, open_session
endpoint = sys.argv[1]
session = open_session(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
answer = lambda sample: session.put("ping/back", b"y", express=True, congestion_control=BLOCK)
subscriber = session.declare_subscriber("ping/out", answer)
time.sleep(float(sys.argv[2]))
session.close()
"""


def round_trip() -> str:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(listen=[endpoint])
    echo = subprocess.Popen([sys.executable, "-c", PING, endpoint, "8"])
    came = threading.Event()
    subscriber = session.declare_subscriber("ping/back", lambda sample: came.set())  # noqa: F841
    time.sleep(2.0)
    from curvetrack.swarm.bus import BLOCK

    times = []
    for _ in range(300):
        came.clear()
        began = time.perf_counter()
        session.put("ping/out", b"x" * 32, express=True, congestion_control=BLOCK)
        if came.wait(1.0):
            times.append(time.perf_counter() - began)
    session.close()
    echo.wait(30)
    times_ms = np.array(times) * 1e3
    return (f"loopback round trip ({len(times)} of 300): median {np.median(times_ms):.2f} ms, p95 "
            f"{np.percentile(times_ms, 95):.2f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-loss", action="store_true", help="Leave out the 40 s loss runs.")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("swarm-checks", args.docs, text=True):
        with tempfile.TemporaryDirectory() as directory:
            out = Path(directory)
            print(same_result(out), flush=True)
            print(killed(out), flush=True)
            if not args.skip_loss:
                print(loss(out), flush=True)
        print(round_trip(), flush=True)


if __name__ == "__main__":
    main()
