"""The outside worlds of "Unicycles and fixed-wing aircraft" (docs/explanation/unicycles.md):
curvetrack's controllers driving IR-SIM's differential-drive robots and flying rotorpy's
multirotor, judged by those simulators' own checks (examples/irsim_unicycles.py,
examples/rotorpy_cascade.py).

    .venv/bin/python benchmarks/outside.py [--docs]      (about 3 minutes)
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import sys
from pathlib import Path

from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _example(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def _quiet(function, **kwargs):
    """``function(**kwargs)`` with what the simulators print themselves (their loggers, their
    plotting back-ends) kept out of the table."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return function(**kwargs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/outside-worlds.md")
    args = parser.parse_args()
    irsim, rotorpy = _example("irsim_unicycles"), _example("rotorpy_cascade")
    with published("outside-worlds", args.docs):
        print("| IR-SIM, 6 differential-drive robots, 40 s | MPC cycle | robots in collision (IR-SIM's check) | "
              "farthest from the curve at the end [m] | solves failed |")
        print("|---|---|---|---|---|")
        for seed in (0, 1, 2):
            out = _quiet(irsim.run, seconds=40.0, robots=6, seed=seed)
            d = out["diagnostics"]
            print(f"| seed {seed}, IR-SIM steps of {out['irsim_step_s']:g} s | {out['chosen']['mpc.dt']:g} s | "
                  f"{len(out['robots_in_collision'])} | {out['max_distance_to_curve_m']:.3f} | "
                  f"{d.solver_failures} of {d.solves} |")
        print()
        print("| rotorpy, figure-eight, 40 s | motor lag | RMS error after 10 s, rotorpy [m] | the same controller on "
              "curvetrack's plant [m] | ratio |")
        print("|---|---|---|---|---|")
        for lag in (0.001, 0.005):
            out = _quiet(rotorpy.run, seconds=40.0, lag=lag)
            print(f"| simulate_cascade + HostPlantEngine | {1e3 * lag:g} ms | {out['rms_steady_rotorpy_m']:.5f} | "
                  f"{out['rms_steady_curvetrack_m']:.5f} | {out['rms_steady_rotorpy_m'] / out['rms_steady_curvetrack_m']:.3f} |")


if __name__ == "__main__":
    main()
