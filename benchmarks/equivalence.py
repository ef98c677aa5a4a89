"""Bit for bit: the digests of seeded runs' trajectories, to hold a refactoring against.

    python benchmarks/equivalence.py --record BEFORE.json     # on the code before
    python benchmarks/equivalence.py --compare BEFORE.json    # on the code after: same or DIFFERENT per run

Each run goes through the command line (``curvetrack run``, ``curvetrack swarm``), so the script
does not depend on the package's internals. A run's digest is the SHA-256 of every array of
its trajectory.npz and of solves.npz but the solve times (dtype, shape and bytes); its
metrics.json without the wall-clock figures is compared key by key (keys added since are not). The runs: every ``scenarios/dmpc-*.toml`` at its full
length with the fast backend, a lossy network with a crash, the barrier
filter on double integrators, the law alone (``mpc.mode = "none"``), and a 12-agent swarm at
``--pace 0`` (10 s); the cascade's quad-4, quad-8 (also without avoidance and with the safety filter),
quad-figure-eight and quad-obstacles (both obstacle rules). About 5 minutes on two cores.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
FAST = ["--set", 'mpc.solver="fast"']
SMALL = "scenarios/dmpc-distributed-small.toml"

CASES = {
    **{path.stem: ["run", f"scenarios/{path.name}", *FAST] for path in sorted((ROOT / "scenarios").glob("dmpc-*.toml"))},
    "quad-4": ["run", "scenarios/quad-4.toml"],
    "quad-8": ["run", "scenarios/quad-8.toml"],
    "quad-figure-eight": ["run", "scenarios/quad-figure-eight.toml"],
    "quad-obstacles": ["run", "scenarios/quad-obstacles.toml"],
    "quad-obstacles, repulsion": ["run", "scenarios/quad-obstacles.toml", "--set", 'obstacles.cascade="repulsion"'],
    "quad-8, no avoidance": ["run", "scenarios/quad-8.toml", "--set", "robots.avoidance=false", "--set", "duration=20.0"],
    "quad-8, safety filter": ["run", "scenarios/quad-8.toml", "--set", 'safety.filter="cbf"', "--set", "duration=20.0"],
    "lossy network": ["run", SMALL, *FAST, "--set", "network.loss=0.2", "--set", "network.delay=0.004",
                      "--set", "network.jitter=0.004", "--set", 'fault=[{robot = 4, at = 10.0, kind = "crash"}]'],
    "safety filter, double": ["run", SMALL, *FAST, "--set", 'safety.filter="cbf"', "--set", 'robots.dynamics="double"'],
    "mode none": ["run", SMALL, *FAST, "--set", 'mpc.mode="none"'],
    "swarm, 12 agents, pace 0": ["swarm", SMALL, *FAST, "--set", "duration=10.0", "--pace", "0"],
}
# wall-clock figures: they differ between any two runs
TIMED = ("wall_time_s", "real_time_factor", "solve_time_ms", "solve_time_ms_after_first_cycle", "cycle_time_ms",
         "build_time_s", "safety_time_s", "compute_ms_per_robot_cycle", "solve_time_is_batch_average")


def _digest_arrays(path: Path, skip: tuple[str, ...] = (), order: tuple[str, ...] = ()) -> str:
    """The digest of an npz's arrays; with ``order``, its rows sorted by those arrays first (the
    swarm's world records each cycle's solves in the order the agents' messages came)."""
    digest = hashlib.sha256()
    with np.load(path) as data:
        rows = np.lexsort([data[key] for key in reversed(order)]) if order else slice(None)
        for key in sorted(data.files):
            if key in skip:
                continue
            array = np.ascontiguousarray(data[key][rows])
            digest.update(f"{key}:{array.dtype.str}:{array.shape}".encode())
            digest.update(array.tobytes())
    return digest.hexdigest()[:16]


def digest_run(directory: Path) -> dict:
    metrics = json.loads((directory / "metrics.json").read_text())
    kept = {key: value for key, value in metrics.items() if key not in TIMED}
    out = {"trajectory": _digest_arrays(directory / "trajectory.npz"), "metrics": kept}
    if (directory / "solves.npz").exists():
        out["solves"] = _digest_arrays(directory / "solves.npz", skip=("time_s",),
                                       order=("cycle", "robot", "iteration"))
    return out


def run_all(echo=print) -> dict:
    results = {}
    with tempfile.TemporaryDirectory() as scratch:
        for name, argv in CASES.items():
            out = Path(scratch) / name.replace(" ", "_").replace(",", "")
            command = [sys.executable, "-m", "curvetrack.cli", *argv, "--out", str(out), "--no-plots", "--no-report",
                       "--quiet"]
            done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=1800)
            if done.returncode != 0:
                results[name] = {"error": (done.stderr.strip().splitlines() or ["?"])[-1]}
            else:
                results[name] = digest_run(out)
            echo(f"{name}: " + ", ".join(f"{k} {v}" for k, v in results[name].items() if k != "metrics"))
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument("--record", type=Path, help="write the digests to this JSON file")
    what.add_argument("--compare", type=Path, help="compare with the digests in this JSON file")
    args = parser.parse_args()
    results = run_all()
    if args.record:
        args.record.write_text(json.dumps(results, indent=1) + "\n")
        print(f"wrote {args.record}")
        return
    before = json.loads(args.compare.read_text())
    same = new = 0
    for name, now in results.items():
        if name not in before:  # a scenario shipped since: nothing to compare it with
            new += 1
            print(f"{'new':9} {name}")
            continue
        then = before[name]
        changed = [part for part in ("trajectory", "solves") if then.get(part) != now.get(part)]
        # every metric of before with the same value (metrics added since are not compared)
        changed += [f"metrics.{key}" for key, value in then.get("metrics", {}).items()
                    if now.get("metrics", {}).get(key) != value]
        verdict = "DIFFERENT" if changed or "error" in now else "same"
        same += verdict == "same"
        print(f"{verdict:9} {name}" + ("" if verdict == "same" else f": {', '.join(changed) or now.get('error')}"))
    print(f"{same} of {len(results) - new} runs bit for bit the same" + (f" ({new} new)" if new else ""))
    sys.exit(0 if same == len(results) - new else 1)


if __name__ == "__main__":
    main()
