"""The swarm under load and failure: where an agent's CPU goes, agents killed at start-up and
mid-run, the launcher signalled, a slow robot in synchronous and asynchronous teams, and 40
agents at real time (docs/explanation/swarm.md, "Robustness and cost").

    python benchmarks/swarm_robustness.py [--cases cpu controller kill-start kill-mid signals slow forty filter] [--seeds 10] [--docs]

- ``cpu``: 12 agents, five ADMM iterations, fast backend, ``--pace 0``, 10 s: each agent's CPU
  per cycle as it reads it itself (``time.process_time`` over the cycles, every thread; the main
  thread; the solves' wall time; Zenoh's threads from ``/proc/self/task``), the median and the
  largest over the agents, and the start-up (process creation to the first cycle);
- ``controller``: one robot's controller cycle (``DmpcController.step``, five iterations, fast,
  two neighbours) with its messages handed over in process by a stub ``Links``: the CPU that is
  the agent's mathematics, without Zenoh;
- ``kill-start``: ``kill -9`` of one agent 0.3 s after ``curvetrack swarm`` started it (before the
  handshake): the exit status, the wall time to the end, what the world printed;
- ``kill-mid``: ``--pace 1``, ``kill -9`` of agent ``seed mod 12`` 5 s after the agents
  connected, 15 s runs, ``--seeds`` seeds: collisions, the closest any robot came to the dead one;
- ``signals``: SIGTERM, SIGKILL and SIGINT of the launcher mid-run: the processes of the swarm
  left 5 s later (by PID), and the files saved;
- ``slow``: 12 robots at ``--pace 1``, robot 0 ``slow`` (factor 10) from t = 0, 30 s, both
  ``mpc.synchrony`` modes: W(t_f), collisions, the others' missed thetas, the oldest theta applied;
- ``forty``: 12, 20 and 40 agents (``--counts``) at ``--pace 1``, 20 s, both modes;
- ``filter``: 12 double integrators at ``--pace 1``, 20 s, the safety filter on (the stopping
  barrier) in the agents (``--filter-in agents``: ten Sense/Command round trips per cycle) and in
  the world, and in the agents with robot 0 crashing or going silent at 10 s (states from
  messages): collisions, the closest approach, missed thetas, filtered commands that came late,
  the cycle latency, the wall time against the run's 20 s, and the agents' CPU per cycle.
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

from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

SMALL = "dmpc-distributed-small"
FAST = ["--set", 'mpc.solver="fast"']


def cli(*arguments: str) -> list[str]:
    return [sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])", *arguments]


class Launched:
    """``curvetrack swarm`` in the background, its stderr read line by line."""

    def __init__(self, out: Path, *sets: str, scenario: str = SMALL, pace: float = 0.0, outputs: bool = False):
        self.began = time.monotonic()
        quiet = [] if outputs else ["--no-plots", "--no-report"]
        self.process = subprocess.Popen(cli("swarm", scenario, "--out", str(out), "--pace", str(pace), *quiet,
                                            *FAST, *sets),
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
        self.lines: list[str] = []
        self.connected = threading.Event()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stderr:
            self.lines.append(line.rstrip())
            if "agents connected" in line:
                self.connected.set()

    def agents(self) -> list[int]:
        """The agents' PIDs, robot by robot, as the launcher printed them."""
        for _ in range(600):
            for line in self.lines:
                if "agents (pids " in line:
                    return [int(p) for p in line.split("agents (pids ", 1)[1].split(")", 1)[0].split(", ")]
            time.sleep(0.05)
        raise RuntimeError("the launcher did not print its agents' PIDs")

    def wait(self, timeout: float = 600.0) -> int:
        return self.process.wait(timeout)


def files(out: Path) -> tuple[dict, dict]:
    return json.loads((out / "metrics.json").read_text()), json.loads((out / "network.json").read_text())


def cpu(scratch: Path) -> None:
    table: dict = {}
    notes = []
    for synchrony in ("sync", "async"):
        out = scratch / f"cpu-{synchrony}"
        Launched(out, "--set", "duration=10.0", "--set", f'mpc.synchrony="{synchrony}"').wait()
        _, network = files(out)
        rows = [a["cpu"] for a in network["agents"].values() if a.get("cpu")]
        zenoh = [sum(v for k, v in r["threads_ms_per_cycle"].items()
                     if k.split("-")[0] in ("rx", "tx", "net", "acc", "app")) for r in rows]
        for label, values in (("CPU, the whole process [ms]", [r["process_ms_per_cycle"] for r in rows]),
                              ("CPU, the main thread [ms]", [r["main_thread_ms_per_cycle"] for r in rows]),
                              ("the solves (wall) [ms]", [r["solve_ms_per_cycle"] for r in rows]),
                              ("CPU, Zenoh's threads [ms]", zenoh),
                              ("start-up, process creation to the first cycle (wall) [s]",
                               [r["startup_wall_s"] for r in rows]),
                              ("start-up CPU [s]", [r["startup_cpu_s"] for r in rows])):
            table.setdefault(label, []).append(f"{np.median(values):.2f} / {np.max(values):.2f}")
        notes.append(f"{synchrony}: {network['messages_per_cycle']:.0f} messages per cycle (all agents), cycle latency "
                     f"median {network['cycle_latency_ms']['median']:.1f} ms")
    print("| per agent, per cycle (12 agents, 5 iterations, fast, `--pace 0`): median / largest | sync | async |")
    print("|---|---|---|")
    for label, cells in table.items():
        print(f"| {label} | {' | '.join(cells)} |")
    print("\n" + "; ".join(notes) + "\n")


def controller(scratch: Path) -> None:
    from curvetrack.admm.agent import Neighbourhood
    from curvetrack.admm.network import CycleView, Links
    from curvetrack.dmpc import DmpcController, compose
    from curvetrack.scenario.load import load_scenario

    class Stub(Links):  # robot 0 with neighbours 1 and 2 at 0.9 m; every message arrives at once
        rows, on_loss, stale_states = np.array([0]), "stale", "predict"

        def begin(self, cycle, measured, theta, comm_range, max_neighbours):
            nb = Neighbourhood(np.array([[0, 1, 2]]), np.array([[0, 1, 1]]), np.array([2]))
            x0 = (measured[0] + np.array([[0.0, 0.0], [0.9, 0.0], [0.0, 0.9]]))[None]
            return CycleView(nb, np.zeros((1, 3), bool), x0, np.tile(theta[:, None], (1, 3, 1)), np.array([True]),
                             np.zeros((1, 3), int), np.array([False]))

        def proposals(self, view, theta, y, iteration):
            return theta, y, np.ones(view.nb.slots.shape, bool)

        def consensus(self, view, z, iteration):
            return np.tile(z[:, None], (1, 3, 1)), np.ones(view.nb.slots.shape, bool)

    blocks = compose(load_scenario(SMALL, ['mpc.solver="fast"']))
    stepper = DmpcController.from_blocks(blocks, links=Stub())
    position = np.array([[1.0, 0.5]])
    for _ in range(50):
        stepper.step(position)
    cycles, began = 500, time.thread_time()
    for _ in range(cycles):
        stepper.step(position)
    print(f"one robot's controller cycle, messages in process: {1e3 * (time.thread_time() - began) / cycles:.2f} ms "
          f"of CPU ({1e3 * sum(stepper.log.time[-5 * cycles:]) / cycles:.2f} ms of it the five solves)\n")


def kill_start(scratch: Path) -> None:
    out = scratch / "kill-start"
    run = Launched(out, "--set", "duration=5.0")
    victim = run.agents()[3]  # as soon as the launcher has started them: well before the handshake ends
    time.sleep(0.3)
    killed = time.monotonic()
    os.kill(victim, signal.SIGKILL)
    code = run.wait()
    said = [line for line in run.lines if "died before" in line or "error" in line]
    metrics, network = files(out) if code == 0 else ({}, {})
    print(f"kill -9 of an agent 0.3 s after the launcher started it: exit {code}, ended {time.monotonic() - killed:.1f} s after the "
          f"kill; the world said: {said[0] if said else '(nothing)'}; crashes {network.get('crashes')}; collisions "
          f"{metrics.get('collisions')}\n")


def kill_mid(scratch: Path, seeds: int) -> None:
    print("| seed | killed | collisions | closest to the dead robot [m] | contact at [m] |")
    print("|---|---|---|---|---|")
    total = 0
    for seed in range(1, seeds + 1):
        out = scratch / f"kill-mid-{seed}"
        victim = seed % 12
        run = Launched(out, "--set", "duration=15.0", "--set", f"seed={seed}", pace=1.0)
        run.connected.wait(120)
        time.sleep(5.0)
        kids = run.agents()
        os.kill(kids[victim], signal.SIGKILL)
        run.wait()
        metrics, network = files(out)
        data = np.load(out / "trajectory.npz")
        position = data["position"]
        gap = np.linalg.norm(position - position[:, victim: victim + 1], axis=2)
        gap[:, victim] = np.inf
        total += metrics["collisions"]
        print(f"| {seed} | {victim} | {metrics['collisions']} | {gap.min():.3f} | {2 * 0.3:.1f} |", flush=True)
    print(f"\n{total} collisions in {seeds} runs\n")


def signals(scratch: Path) -> None:
    print("| signal to the launcher | exit | processes of the swarm left 5 s later | files saved |")
    print("|---|---|---|---|")
    for name in ("SIGTERM", "SIGKILL", "SIGINT"):
        out = scratch / f"signal-{name}"
        run = Launched(out, "--set", "duration=30.0", outputs=True)  # the figures and report.html too
        run.connected.wait(120)
        time.sleep(2.0)
        kids = run.agents()
        os.kill(run.process.pid, getattr(signal, name))
        code = run.wait()
        time.sleep(5.0)
        left = [pid for pid in kids + [run.process.pid] if Path(f"/proc/{pid}").exists()
                and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()]
        for pid in left:
            os.kill(pid, signal.SIGKILL)
        saved = sorted(p.name for p in out.iterdir()) if out.exists() else []
        print(f"| {name} | {code} | {len(left)} | {', '.join(saved) if saved else '(none)'} |", flush=True)
    print()


def modes(scratch: Path, label: str, count: int, duration: float, extra: list[str]) -> None:
    print(f"| {label} | synchrony | W(t_f) | collisions | missed thetas (all) | missed, the others | oldest theta "
          "applied [cycles] | cycle latency median [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    for synchrony in ("sync", "async"):
        out = scratch / f"{label}-{synchrony}"
        sets = ["--set", f"duration={duration}", "--set", f"robots.count={count}", "--set",
                f'mpc.synchrony="{synchrony}"', *extra]
        scenario = "dmpc-distributed-20" if count > 12 else SMALL
        run = Launched(out, *sets, scenario=scenario, pace=1.0)
        code = run.wait()
        if code != 0:
            print(f"| {count} robots | {synchrony} | exit {code}: {run.lines[-1] if run.lines else ''} | | | | | |")
            continue
        metrics, network = files(out)
        missed = network["missed_per_robot"]
        others = sum(missed[1:]) if "slow" in label else sum(missed)
        print(f"| {count} robots | {synchrony} | {metrics['W_final']:.4g} | {metrics['collisions']} | "
              f"{network['missed_thetas']} of {count * network['cycles']} | {others} | {network['theta_age_max']} | "
              f"{network['cycle_latency_ms']['median']:.1f} |", flush=True)
    print()


def filter_rounds(scratch: Path) -> None:
    print("| 12 double integrators, `--pace 1`, 20 s | collisions | min margin [m] | missed thetas | filtered commands "
          "late | cycle latency median [ms] | wall time [s] | agent CPU per cycle, median [ms] |")
    print("|---|---|---|---|---|---|---|---|")
    cases = [("filter in the agents", ["--filter-in", "agents"]), ("filter in the world", ["--filter-in", "world"]),
             ("agents, robot 0 crashes at 10 s", ["--filter-in", "agents", "--set",
                                                  'fault=[{robot = 0, at = 10.0, kind = "crash"}]']),
             ("agents, robot 0 silent from 10 s", ["--filter-in", "agents", "--set",
                                                   'fault=[{robot = 0, at = 10.0, kind = "silent"}]'])]
    for label, extra in cases:
        out = scratch / f"filter-{len(label)}-{extra[1]}"
        began = time.monotonic()
        run = Launched(out, "--set", "duration=20.0", "--set", 'robots.dynamics="double"', "--set",
                       'safety.filter="cbf"', *extra, pace=1.0)
        code = run.wait()
        wall = time.monotonic() - began
        if code != 0:
            print(f"| {label} | exit {code}: {run.lines[-1] if run.lines else ''} | | | | | | |")
            continue
        metrics, network = files(out)
        cpu_ms = [a["cpu"]["process_ms_per_cycle"] for a in network["agents"].values() if a.get("cpu")]
        print(f"| {label} | {metrics['collisions']} | {metrics['min_margin']:.3f} | {network['missed_thetas']} of "
              f"{12 * network['cycles']} | {network['filter_missed']} of {metrics['safety_steps']} | "
              f"{network['cycle_latency_ms']['median']:.1f} | {wall:.1f} | {np.median(cpu_ms):.2f} |", flush=True)
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", nargs="+", default=["cpu", "controller", "kill-start", "kill-mid", "signals", "slow", "forty",
                                                       "filter"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--counts", type=int, nargs="+", default=[12, 20, 40], help="agents at real time (forty)")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as scratch, published("swarm-robustness", args.docs):
        scratch = Path(scratch)
        for case in args.cases:
            print(f"**{case}**\n")
            if case == "cpu":
                cpu(scratch)
            elif case == "controller":
                controller(scratch)
            elif case == "kill-start":
                kill_start(scratch)
            elif case == "kill-mid":
                kill_mid(scratch, args.seeds)
            elif case == "signals":
                signals(scratch)
            elif case == "slow":
                modes(scratch, "slow robot 0 (factor 10)", 12, 30.0,
                      ["--set", 'fault=[{robot = 0, at = 0.0, kind = "slow", factor = 10.0}]'])
            elif case == "forty":
                for count in args.counts:
                    modes(scratch, f"{count} agents", count, 20.0, [])
            elif case == "filter":
                filter_rounds(scratch)


if __name__ == "__main__":
    main()
