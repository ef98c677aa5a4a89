"""What a run's outputs cost beside the run itself (issue 29, "Outputs"): quad-8 for 80 s with the
default outputs, and a 1000-robot DMPC run (the law alone, 40 s) for its report.

    python benchmarks/outputs.py [--repeats 3] [--robots 1000] [--docs]

For quad-8: the whole ``curvetrack run quad-8`` process (wall, a subprocess), its loop (the run's
``wall_time_s``), the figures (``RunResult.plot``) and report.html (``RunResult.report``) of the
saved run, each the median of ``--repeats`` in this process after one warm-up, and the process's
real-time factor (80 s over its wall time). For the 1000 robots: report.html's time and size.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def timed(call, repeats: int) -> float:
    call()  # warm-up: maps built, modules imported
    values = []
    for _ in range(repeats):
        began = time.perf_counter()
        call()
        values.append(time.perf_counter() - began)
    return statistics.median(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--robots", type=int, default=1000)
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/")
    args = parser.parse_args()
    import curvetrack as ct

    with tempfile.TemporaryDirectory() as scratch, published("outputs", args.docs):
        scratch = Path(scratch)
        process = []
        for k in range(args.repeats):
            began = time.perf_counter()
            subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", "quad-8", "--out", str(scratch / f"q{k}"), "-q"],
                           check=True, stdout=subprocess.DEVNULL)
            process.append(time.perf_counter() - began)
        run = ct.load(scratch / "q0")
        (scratch / "figures").mkdir()
        figures = timed(lambda: run.plot(scratch / "figures"), args.repeats)
        report = timed(lambda: run.report(scratch / "figures" / "report.html"), args.repeats)
        whole = statistics.median(process)
        print("| quad-8, 80 s | median [s] |")
        print("|---|---|")
        print(f"| whole process, default outputs | {whole:.2f} ({80.0 / whole:.1f}x real time) |")
        print(f"| its loop (wall_time_s) | {run.metrics.wall_time_s:.2f} |")
        print(f"| figures | {figures:.3f} |")
        print(f"| report.html | {report:.3f} |")
        big = scratch / "big"
        subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", "dmpc-distributed-small", "--out", str(big), "-q",
                        "--no-plots", "--no-report", "--set", f"robots.count={args.robots}", "--set", 'mpc.mode="none"',
                        "--set", "duration=40.0", "--set", "robots.start_box=[-40.0, 40.0, -40.0, 40.0]"],
                       check=True, stdout=subprocess.DEVNULL)
        large = ct.load(big)
        page = big / "report.html"
        seconds = timed(lambda: large.report(page), max(1, args.repeats - 1))
        print(f"\n{args.robots} robots, 40 s (the law alone): report.html {seconds:.2f} s, {page.stat().st_size / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
