"""Cycle latency of the swarm (one process per robot over Zenoh) on this machine: 4, 12 and 20
agents on the small curve, single integrators, at real time (``--pace 1``, 10 Hz) and as fast as
the agents answer (``--pace 0``).

    python benchmarks/swarm_latency.py [--duration 10] [--counts 4 12 20] [--paces 1 0]

Per run, from its network.json: the cycle latency (the world publishes the measured states ->
it has every theta), median / p95 / max; the cycles whose theta missed the period (pace 1);
messages and bytes per cycle; the messages that missed their round's deadline. The agents
share the machine's cores with the world (and with whatever else runs on it).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile

from pathlib import Path
from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

SCENARIO = {4: ("dmpc-distributed-small", ["robots.count=4"]),
            12: ("dmpc-distributed-small", []),
            20: ("dmpc-distributed-20", [])}


def run(count: int, pace: float, duration: float) -> dict:
    path, sets = SCENARIO.get(count, ("dmpc-distributed-small", [f"robots.count={count}"]))
    with tempfile.TemporaryDirectory() as out:
        arguments = ["swarm", path, "--out", out, "--no-plots", "-q", "--pace", str(pace), "--set",
                     f"duration={duration}", "--set", 'mpc.solver="fast"']
        for value in sets:
            arguments += ["--set", value]
        subprocess.run([sys.executable, "-c", "import sys; from curvetrack.cli import main; main(sys.argv[1:])",
                        *arguments], check=True, stdout=subprocess.DEVNULL)
        network = json.loads((Path(out) / "network.json").read_text())
        metrics = json.loads((Path(out) / "metrics.json").read_text())
    agents = [a for a in network["agents"].values() if "sent" in a]
    return {"count": count, "pace": pace, "latency": network["cycle_latency_ms"], "missed": network["missed_thetas"],
            "cycles": network["cycles"], "messages": network["messages_per_cycle"], "bytes": network["bytes_per_cycle"],
            "late_rounds": sum(a["missing"] for a in agents), "collisions": metrics["collisions"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--counts", type=int, nargs="+", default=[4, 12, 20])
    parser.add_argument("--paces", type=float, nargs="+", default=[1.0, 0.0])
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/ (the documentation includes it)")
    args = parser.parse_args()
    with published("swarm-latency", args.docs):
        print("| agents | pace | cycle latency median / p95 / max [ms] | thetas missing the period | messages per cycle |"
              " bytes per cycle | messages past their round's deadline | collisions |")
        print("|---|---|---|---|---|---|---|---|")
        for pace in args.paces:
            for count in args.counts:
                r = run(count, pace, args.duration)
                lat = r["latency"]
                missed = f"{r['missed']} of {r['count'] * r['cycles']}" if pace > 0 else "-"
                print(f"| {count} | {pace:g} | {lat['median']:.1f} / {lat['p95']:.1f} / {lat['max']:.1f} | {missed} | "
                      f"{r['messages']:.0f} | {r['bytes']:.0f} | {r['late_rounds']} | {r['collisions']} |", flush=True)


if __name__ == "__main__":
    main()
