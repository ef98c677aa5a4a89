"""What a run's outputs cost beside the run itself (issue 29, "Outputs"): quad-8 for 80 s with the
default outputs, and a 1000-robot DMPC run (the law alone, 40 s) for its report.

    python benchmarks/outputs.py [--repeats 3] [--robots 1000] [--duration 40] [--docs]
    python benchmarks/outputs.py --robots 5000 --duration 60     # a report decimated to fit 20 MB

For quad-8: the whole ``curvetrack run quad-8`` process (wall, a subprocess), its loop (the run's
``wall_time_s``), the figures (``RunResult.plot``: by default in as many processes as this one may
use CPUs, and in this process alone, taking turns, also while another process keeps a core busy;
and each figure alone) and report.html
(``RunResult.report``) of the saved run, trajectory.npz written stored and compressed, each the
median of ``--repeats`` in this process after one warm-up, and the process's real-time factor (80 s
over its wall time); one evaluation of the curve's surfaces at 64 points through ``Mapped`` and
through CasADi's own call. For the 1000 robots: report.html's time and size.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _pages import published  # noqa: E402 - benchmarks/ is on the path of its scripts


def alternated(calls, repeats: int) -> list[float]:
    """Each call's median over ``repeats``, the calls taking turns (one warm-up each): a slow
    phase of a shared machine then slows them alike."""
    for call in calls:
        call()
    values = [[] for _ in calls]
    for _ in range(repeats):
        for call, seconds in zip(calls, values):
            began = time.perf_counter()
            call()
            seconds.append(time.perf_counter() - began)
    return [statistics.median(seconds) for seconds in values]


def timed(call, repeats: int) -> float:
    """One call's median over ``repeats`` after a warm-up (maps built, modules imported)."""
    return alternated([call], repeats)[0]


def with_a_core_busy(call):
    """``call()`` while a process of ours spins on one core (ended by its PID; it stops by itself
    after two minutes)."""
    spinner = subprocess.Popen([sys.executable, "-c", "import time\nend = time.time() + 120\nwhile time.time() < end: pass"])
    try:
        time.sleep(0.3)  # it runs before the figures do
        return call()
    finally:
        spinner.kill()
        spinner.wait()


def per_figure(run, folder: Path, repeats: int) -> dict:
    """Each of the cascade's three figures alone (views/plots.py draws them in plot_cascade_run)."""
    from curvetrack.views import plots

    return {"trajectories_3d.png": timed(lambda: plots._quad_trajectories(
                run, folder / "t.png", plots._curve_at_both_ends(run), "t"), repeats),
            "W.png": timed(lambda: plots._quad_W(run, folder / "w.png"), repeats),
            "inputs.png": timed(lambda: plots._quad_inputs(run, folder / "i.png"), repeats)}


def npz_costs(run, folder: Path, repeats: int) -> tuple[float, float, tuple[int, int]]:
    """trajectory.npz written as the runs write it (stored) and compressed: seconds, and sizes."""
    import numpy as np

    from curvetrack.storage import write_npz_atomic

    stored_path, compressed_path = folder / "stored.npz", folder / "compressed.npz"

    def compressed_write():
        with open(compressed_path, "wb") as handle:
            np.savez_compressed(handle, **run.arrays)

    stored = timed(lambda: write_npz_atomic(stored_path, **run.arrays), repeats)
    compressed = timed(compressed_write, repeats)
    return stored, compressed, (stored_path.stat().st_size, compressed_path.stat().st_size)


def mapped_costs(run, calls: int = 2000) -> tuple[float, float]:
    """One evaluation of the curve's surfaces at 64 points: ``Mapped`` (CasADi's in-place buffers)
    against CasADi's own call of the same map with matrices converted both ways."""
    import numpy as np

    from curvetrack.codegen import Mapped
    from curvetrack.curves.spatial import space_curve_from_expressions

    curve = space_curve_from_expressions(run.scenario["curve"]["alpha1"], run.scenario["curve"]["alpha2"])
    points, times = np.random.default_rng(0).uniform(-2, 2, (64, 3)), np.zeros((64, 1))
    mapped, direct = Mapped(curve._function), curve._function.map(64)
    results = {}
    for name, call in (("buffered", lambda: mapped(points, times)),
                       ("direct", lambda: np.asarray(direct(points.T, times.T)).T)):
        call()
        began = time.perf_counter()
        for _ in range(calls):
            call()
        results[name] = (time.perf_counter() - began) / calls
    return results["buffered"], results["direct"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--robots", type=int, default=1000, help="robots of the large run whose report is timed")
    parser.add_argument("--duration", type=float, default=40.0, help="its duration [s]")
    parser.add_argument("--docs", action="store_true", help="also write what this prints to docs/_generated/")
    args = parser.parse_args()
    import curvetrack as ct

    with tempfile.TemporaryDirectory() as scratch, published("outputs", args.docs):
        scratch = Path(scratch)
        process, process_here = [], []
        for k in range(args.repeats):  # taking turns: the default, and the figures in the process alone
            for seconds, setting in ((process, ""), (process_here, "1")):
                began = time.perf_counter()
                subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", "quad-8", "--out",
                                str(scratch / f"q{k}{setting}"), "-q"], check=True, stdout=subprocess.DEVNULL,
                               env={**os.environ, "CURVETRACK_FIGURE_PROCESSES": setting})
                seconds.append(time.perf_counter() - began)
        run = ct.load(scratch / "q0")
        (scratch / "figures").mkdir()
        from curvetrack.views.parallel import figure_processes

        processes = figure_processes(3)
        both = [lambda: run.plot(scratch / "figures"), lambda: run.plot(scratch / "figures", processes=1)]
        figures, figures_here = alternated(both, args.repeats)
        report = timed(lambda: run.report(scratch / "figures" / "report.html"), args.repeats)
        whole = statistics.median(process)
        print("| quad-8, 80 s | median [s] |")
        print("|---|---|")
        print(f"| whole process, default outputs | {whole:.2f} ({80.0 / whole:.1f}x real time) |")
        here = statistics.median(process_here)
        print(f"| whole process, its figures drawn in it alone (`CURVETRACK_FIGURE_PROCESSES=1`) | {here:.2f} "
              f"({80.0 / here:.1f}x) |")
        print(f"| its loop (wall_time_s) | {run.metrics.wall_time_s:.2f} |")
        print(f"| figures ({processes} processes at once, the default here) | {figures:.3f} |")
        print(f"| figures in this process alone (`processes=1`) | {figures_here:.3f} |")
        busy, busy_here = with_a_core_busy(lambda: alternated(both, args.repeats))
        print(f"| figures, another process keeping a core busy: default, alone | {busy:.3f}, {busy_here:.3f} |")
        for name, seconds in per_figure(run, scratch / "figures", args.repeats).items():
            print(f"| &nbsp;&nbsp;{name} | {seconds:.3f} |")
        print(f"| report.html | {report:.3f} |")
        stored, compressed, sizes = npz_costs(run, scratch, args.repeats)
        print(f"| trajectory.npz stored ({sizes[0] / 1e6:.1f} MB; compressed: {sizes[1] / 1e6:.1f} MB, "
              f"{compressed:.3f} s) | {stored:.3f} |")
        buffered, direct = mapped_costs(run)
        print(f"\nThe curve's surfaces at 64 points, one call: {1e6 * buffered:.1f} µs through `Mapped`'s buffers, "
              f"{1e6 * direct:.1f} µs through CasADi's own call.")
        big = scratch / "big"
        half = 40.0 * (args.robots / 1000) ** 0.5  # the start box at the density of 1000 robots in 80 m x 80 m
        subprocess.run([sys.executable, "-m", "curvetrack.cli", "run", "dmpc-distributed-small", "--out", str(big), "-q",
                        "--no-plots", "--no-report", "--set", f"robots.count={args.robots}", "--set", 'mpc.mode="none"',
                        "--set", f"duration={args.duration}", "--set", f"robots.start_box=[{-half}, {half}, {-half}, {half}]"],
                       check=True, stdout=subprocess.DEVNULL)
        large = ct.load(big)
        page = big / "report.html"
        seconds = timed(lambda: large.report(page), max(1, args.repeats - 1))
        hint = re.search(r"(All \d+ samples|\d+ frames: every \d+th of \d+ samples)", " ".join(page.read_text().split()))
        child = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        subprocess.run([sys.executable, "-m", "curvetrack.cli", "report", str(big)], check=True, stdout=subprocess.DEVNULL)
        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # kB: the largest child so far
        peak_text = f", peak memory of `curvetrack report` {peak / 1e6:.2f} GB" if peak > child else ""
        print(f"\n{args.robots} robots, {args.duration:g} s (the law alone): report.html {seconds:.2f} s, "
              f"{page.stat().st_size / 1e6:.1f} MB ({hint.group(1) if hint else '?'}{peak_text})")


if __name__ == "__main__":
    main()
