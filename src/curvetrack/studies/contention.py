"""``curvetrack bench --contention``: the compiled kernels' speed on a busy machine.

A user's machine is never idle. This runs three workloads — the 12-robot 10 s distributed
DMPC with the ``"fast"`` backend, a 1000-robot DMPC cycle, and quad-8 on the compiled engine
— with 0, 1 and 3 competing CPU-bound processes that it starts and stops itself (each also
ends by itself after a few minutes), once with the default threads and once with one thread,
and reports the times and their ratio. The target: under any load the default is never more
than 1.2x slower than one thread under the same load, and on an idle machine it is as fast as
before.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from typing import Callable, Iterator

import numpy as np

__all__ = ["busy_processes", "run_contention", "contention_table"]

_BUSY = "import time\nend = time.time() + {limit}\nwhile time.time() < end:\n    pass\n"


@contextlib.contextmanager
def busy_processes(count: int, limit_s: float = 600.0) -> Iterator[list[int]]:
    """``count`` CPU-bound processes for the duration of the block (each stops by itself after
    ``limit_s``); ended by PID on exit."""
    procs = [subprocess.Popen([sys.executable, "-c", _BUSY.format(limit=limit_s)], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) for _ in range(count)]
    try:
        time.sleep(0.3 if count else 0.0)  # let them reach the CPU
        yield [p.pid for p in procs]
    finally:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGTERM)
        for proc in procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=5)


def _workloads(quick: bool):
    """name -> (prepare(threads) -> run() -> seconds of the timed part, what it measures)."""
    from curvetrack.studies.bench import _scaled_dmpc
    from curvetrack.experiments.cascade import build_cascade_config
    from curvetrack.dmpc import compose
    from curvetrack.mpc.fast import FastBackend
    from curvetrack.scenario.load import load_scenario
    from curvetrack.sim.cascade import simulate_cascade
    from curvetrack.sim.dmpc import simulate_dmpc
    from curvetrack.sim.engines import CompiledEngine

    base = "dmpc-distributed-small"  # the shipped scenarios
    small = compose(load_scenario(base, ['mpc.solver="fast"', f"duration={2.0 if quick else 10.0}"]))
    large = compose(_scaled_dmpc(base, 200 if quick else 1000, 2 if quick else 3))
    quad = build_cascade_config(load_scenario("quad-8", [f"duration={2.0 if quick else 30.0}"]))

    def dmpc(config, per_cycle: bool):
        def prepare(threads):
            backend = FastBackend() if threads is None else FastBackend(threads=threads)
            simulate_dmpc(replace(config, duration=config.ocp.dt), backend)  # compile and warm up, untimed

            def run():
                trace = simulate_dmpc(config, backend)
                return trace.wall_time_s / (config.cycles if per_cycle else 1)

            return run

        return prepare

    def cascade(threads):
        engine = CompiledEngine() if threads is None else CompiledEngine(threads=threads)
        simulate_cascade(replace(quad, duration=0.1), engine)

        def run():
            return simulate_cascade(quad, engine).wall_time_s

        return run

    return {
        f"dmpc-12 fast, {small.duration:g} s [s]": dmpc(small, False),
        f"dmpc-{large.initial_positions.shape[0]} cycle [s]": dmpc(large, True),
        f"quad-8, {quad.duration:g} s [s]": cascade,
    }


def run_contention(quick: bool = False, loads=(0, 1, 3), repeats: int = 5,
                   echo: Callable[[str], None] = lambda _: None) -> dict:
    """Per workload and load: the median time with the default threads and with one thread,
    measured alternately in the same load (so that both see the same machine)."""
    from curvetrack.codegen import default_threads

    workloads = _workloads(quick)
    out: dict = {"default_threads_idle": default_threads(), "loads": list(loads), "workloads": {}}
    for name, prepare in workloads.items():
        rows = {}
        for load in loads:
            with busy_processes(load):
                runs = {"default": prepare(None), "one": prepare(1)}
                times: dict[str, list[float]] = {"default": [], "one": []}
                for _ in range(1 if quick else repeats):
                    for which, run in runs.items():
                        times[which].append(run())
            default, one = float(np.median(times["default"])), float(np.median(times["one"]))
            rows[str(load)] = {"default_s": default, "one_thread_s": one, "ratio": default / one}
            echo(f"  {name}, {load} busy: default {default:.4g}, one thread {one:.4g}, ratio {default / one:.2f}")
        out["workloads"][name] = rows
    return out


def contention_table(report: dict) -> str:
    loads = report["loads"]
    header = ["workload", *[f"{load} busy: default / 1 thread (ratio)" for load in loads]]
    rows = []
    for name, by_load in report["workloads"].items():
        rows.append([name, *[f"{r['default_s']:.4g} / {r['one_thread_s']:.4g} ({r['ratio']:.2f})"
                             for r in (by_load[str(load)] for load in loads)]])
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    line = lambda cells: "  ".join(str(c).ljust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths]), *map(line, rows)])
