"""``curvetrack bench``: the speed figures of docs/explanation/speed.md, measured side by side in one run.

1. **Solvers.** Run short distributed DMPC scenarios (both avoidance schemes, both dynamics)
   with the fast backend while recording every local problem as it was handed to the backend
   (parameters, warm start, and which call it came in). Then solve every recorded problem with
   every backend, one backend after the other in the same process: the fast backend in the
   batches the run formed (one C call per ADMM iteration; time per solve = batch time / batch
   size), then Ipopt one by one (its own per-solve times). (Interleaving the two per call slowed
   the fast solves: Ipopt evicts them from the caches between calls, which no run with the fast
   backend does.)
   Costs of both solutions are evaluated by the problem's own CasADi cost function, so the
   gap is measured by neither solver. Relative gap = (f_fast - f_ipopt) / max(|f_ipopt|, 1e-9),
   over problems where Ipopt converged; positive means fast is worse.
2. **Quadrotors.** The full cascade (1 kHz plant, 100 Hz controller, 10 Hz field) for 1, 8 and
   64 vehicles, 30 s of quad-8 (disturbances from 20 s): simulated seconds per wall second, on
   the compiled engine and (over 3 s) the mapped engine (CasADi's virtual machine, no compiler).
3. **DMPC cycles.** Distributed MPC (fast backend) for 12, 100 and 1000 robots at a fixed
   density: start box and curve both scaled by sqrt(N / 12); wall time per MPC cycle (all
   agents, all ADMM iterations, the plant and the collision checks).
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from curvetrack.admm.agent import local_groups
from curvetrack.curves.library import quartic
from curvetrack.experiments.cascade import build_cascade_config
from curvetrack.dmpc import compose
from curvetrack.mpc.backends import IpoptBackend
from curvetrack.mpc.fast import FastBackend
from curvetrack.scenario.load import load_scenario, validate
from curvetrack.sim.cascade import simulate_cascade
from curvetrack.sim.dmpc import simulate_dmpc
from curvetrack.sim.engines import CompiledEngine, MappedEngine
from curvetrack.views.tables import markdown_table

__all__ = ["RecordingBackend", "bench_solvers", "bench_quadrotors", "bench_dmpc_scaling", "run_bench", "machine"]


@dataclass
class RecordingBackend:
    """Wraps a backend with ``solve_agents`` (the fast one) and keeps every ADMM iteration it
    solves: ``calls[i]`` its local problems [(problem, params, theta0), ...] grouped by neighbour
    count, ``agent_calls[i]`` the agent arrays, to replay the call as the run made it."""

    inner: object
    calls: list = field(default_factory=list)
    agent_calls: list = field(default_factory=list)  # (problem_for, (x0, y, z, theta0, counts))

    @property
    def name(self) -> str:
        return self.inner.name

    def solve(self, problem, params, theta0, bounds=None):  # not an ADMM iteration (a central problem): not recorded
        return self.inner.solve(problem, params, theta0, bounds)

    def solve_agents(self, problem_for, x0, y, z, theta0, counts, fixed=None):
        arrays = tuple(np.array(a) for a in (x0, y, z, theta0, counts))
        groups, _ = local_groups(*arrays[:4], arrays[4], problem_for)
        self.calls.append(groups)
        self.agent_calls.append((problem_for, arrays))
        return self.inner.solve_agents(problem_for, *arrays, fixed=fixed)


SOLVER_CASES = {  # label -> scenario overrides of dmpc-distributed-small
    "single, exponential": [],
    "single, set": ['mpc.avoidance="set"'],
    "double, exponential": ['robots.dynamics="double"'],
    "double, set": ['robots.dynamics="double"', 'mpc.avoidance="set"'],
}


def bench_solvers(base: str, duration: float, echo: Callable[[str], None] = lambda _: None) -> dict:
    """Record the local problems of short runs and solve each with both backends."""
    fast, ipopt, one_thread = FastBackend(), IpoptBackend(), FastBackend(threads=1)
    cases = {}
    for label, overrides in SOLVER_CASES.items():
        scenario = load_scenario(base, [*overrides, f"duration={duration}", 'mpc.solver="fast"'])
        recorder = RecordingBackend(FastBackend())
        simulate_dmpc(compose(scenario), recorder)
        echo(f"  {label}: recorded {sum(len(g[1]) for c in recorder.calls for g in c)} local problems")
        times = {"ipopt": [], "fast": []}
        gaps, violations, fails = [], [], {"ipopt": 0, "fast": 0}
        # Pass 1: the fast backend, timed as the run calls it (one call per ADMM iteration), with
        # its default threads and with one.
        fast_results, single = [], []
        for problem_for, arrays in recorder.agent_calls:
            whole = fast.solve_agents(problem_for, *arrays)
            times["fast"].extend(whole.solve_time_s.tolist())
            fast_results.append(whole)
        for problem_for, arrays in recorder.agent_calls:
            single.extend(one_thread.solve_agents(problem_for, *arrays).solve_time_s.tolist())
        # Pass 2: Ipopt on every recorded problem, one by one; then both costed by CasADi.
        count = 0
        for call, (problem_for, arrays), whole in zip(recorder.calls, recorder.agent_calls, fast_results):
            _, members_of = local_groups(*arrays[:4], arrays[4], problem_for)
            for (problem, params, theta0), members in zip(call, members_of):
                isol = ipopt.solve(problem, params, theta0)
                times["ipopt"].extend(isol.solve_time_s.tolist())
                theta_fast = whole.theta[members, : problem.n_theta]
                success_fast = whole.success[members]
                fails["fast"] += int((~success_fast).sum())
                fails["ipopt"] += int((~isol.success).sum())
                cost = problem.cost_function().map(len(params))
                f_fast = np.asarray(cost(theta_fast.T, params.T)).ravel()
                f_ipopt = np.asarray(cost(isol.theta.T, params.T)).ravel()
                ok = isol.success & success_fast
                gaps.extend(((f_fast - f_ipopt) / np.maximum(np.abs(f_ipopt), 1e-9))[ok].tolist())
                violations.append(float(np.max(np.maximum(problem.lb - theta_fast, theta_fast - problem.ub))))
                count += len(params)
        stats = {name: {"median_ms": 1e3 * float(np.median(t)), "p95_ms": 1e3 * float(np.percentile(t, 95))}
                 for name, t in times.items()}
        gaps_arr = np.asarray(gaps)
        cases[label] = {
            "problems": count,
            "ipopt": {**stats["ipopt"], "failures": fails["ipopt"]},
            "fast": {**stats["fast"], "failures": fails["fast"], "batched": True, "threads": fast.threads},
            "fast_one_thread": {"median_ms": 1e3 * float(np.median(single)),
                                "p95_ms": 1e3 * float(np.percentile(single, 95))},
            "median_ratio": stats["ipopt"]["median_ms"] / stats["fast"]["median_ms"],
            "median_ratio_one_thread": stats["ipopt"]["median_ms"] / (1e3 * float(np.median(single))),
            "max_rel_cost_gap": float(gaps_arr.max()) if len(gaps_arr) else None,
            "problems_gap_above_1e-6": int(np.sum(gaps_arr > 1e-6)),
            "max_bound_violation": max(0.0, max(violations)) if violations else 0.0,  # 0: inside the box
        }
        echo(f"  {label}: ipopt median {stats['ipopt']['median_ms']:.3f} ms, fast {stats['fast']['median_ms']:.4f} ms,"
             f" ratio {cases[label]['median_ratio']:.0f}, max gap {cases[label]['max_rel_cost_gap']:.1e}")
    return cases


def _quad_scenario(base: str, count: int, duration: float):
    side = 3.0 * np.sqrt(count / 8)  # 8 vehicles in a 6 m x 6 m box; the same density for more
    return load_scenario(base, [f"duration={duration}", "robots.positions=[]", f"robots.count={count}",
                                f"robots.start_box=[{-side}, {side}, {-side}, {side}, 0.5, 1.5]", "robots.min_separation=0.8"])


def bench_quadrotors(base: str, counts=(1, 8, 64), duration: float = 20.0, echo: Callable[[str], None] = lambda _: None) -> dict:
    """The cascade of ``base`` (quad-8: disturbances from 20 s) for each vehicle count on the
    compiled engine, and for comparison on the mapped engine over a tenth of it."""
    out = {}
    for count in counts:
        config = build_cascade_config(_quad_scenario(base, count, duration))
        trace = simulate_cascade(config, CompiledEngine())
        short = replace(config, duration=duration / 10)
        mapped = simulate_cascade(short, MappedEngine())
        out[str(count)] = {"simulated_s": duration, "wall_s": trace.wall_time_s,
                           "real_time_factor": duration / trace.wall_time_s,
                           "real_time_factor_mapped": short.duration / mapped.wall_time_s}
        echo(f"  {count} quadrotors: {duration / trace.wall_time_s:.1f}x real time "
             f"(mapped engine: {short.duration / mapped.wall_time_s:.1f}x)")
    return out


def _scaled_dmpc(base: str, count: int, cycles: int):
    scale = float(np.sqrt(count / 12))
    scenario = load_scenario(base, [f"robots.count={count}", 'mpc.solver="fast"'])
    data = scenario.model_dump(mode="json")
    data["duration"] = cycles * scenario.mpc.dt
    data["curve"] = {"expr": quartic(0.5 / scale**4, -0.6 / scale**4, 0.3 / scale**4)}
    data["robots"]["start_box"] = [v * scale for v in scenario.robots.start_box]
    return validate(data)


def bench_dmpc_scaling(base: str, counts=(12, 100, 1000), cycles: int = 10,
                       echo: Callable[[str], None] = lambda _: None) -> dict:
    out = {}
    for count in counts:
        config = compose(_scaled_dmpc(base, count, cycles))
        backend = FastBackend()
        simulate_dmpc(_short(config, 1), backend)  # compile / warm up outside the timed run
        trace = simulate_dmpc(config, backend)
        per_cycle = trace.wall_time_s / config.cycles
        out[str(count)] = {"cycles": config.cycles, "s_per_cycle": per_cycle,
                           "mean_neighbours": float(trace.neighbour_counts.mean()),
                           "per_robot_ms": 1e3 * per_cycle / count}
        echo(f"  {count} robots: {per_cycle * 1e3:.1f} ms per cycle, {out[str(count)]['mean_neighbours']:.2f} neighbours")
    return out


def _short(config, cycles: int):
    return replace(config, duration=cycles * config.ocp.dt)


def machine() -> dict:
    info = {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}
    try:
        with open("/proc/cpuinfo") as handle:
            names = [line.split(":", 1)[1].strip() for line in handle if line.startswith("model name")]
        if names:
            info["cpu"] = names[0]
    except OSError:
        pass
    return info


def run_bench(quick: bool = False, echo: Callable[[str], None] = lambda _: None) -> dict:
    """Everything, or (``quick``) a seconds-long smoke version with the same shape."""
    dmpc_base, quad_base = "dmpc-distributed-small", "quad-8"  # the shipped scenarios
    start = time.perf_counter()
    echo("solvers (recorded local problems, both backends):")
    solvers = bench_solvers(dmpc_base, duration=0.5 if quick else 10.0, echo=echo)
    echo("quadrotor cascade:")
    quads = bench_quadrotors(quad_base, counts=(1, 2) if quick else (1, 8, 64), duration=0.5 if quick else 30.0, echo=echo)
    echo("DMPC per cycle:")
    scaling = bench_dmpc_scaling(dmpc_base, counts=(12, 24) if quick else (12, 100, 1000), cycles=2 if quick else 10,
                                 echo=echo)
    return {"machine": machine(), "quick": quick, "solvers": solvers, "quadrotors": quads, "dmpc_cycle": scaling,
            "bench_wall_s": time.perf_counter() - start}


def bench_table(report: dict) -> str:
    """The speed page's tables (Markdown) from a bench report."""

    solver_rows = [
        [label, str(c["problems"]), f"{c['ipopt']['median_ms']:.3f}", f"{c['ipopt']['p95_ms']:.3f}",
         f"{c['fast']['median_ms']:.4f}", f"{c['fast']['p95_ms']:.4f}", f"{c['median_ratio']:.0f}",
         f"{c['fast_one_thread']['median_ms']:.4f}", f"{c['median_ratio_one_thread']:.0f}",
         f"{c['max_rel_cost_gap']:.1e}" if c["max_rel_cost_gap"] is not None else "-",
         f"{c['ipopt']['failures']} / {c['fast']['failures']}"]
        for label, c in report["solvers"].items()
    ]
    threads = next(iter(report["solvers"].values()))["fast"]["threads"] if report["solvers"] else 1
    parts = [markdown_table(["dynamics, avoidance", "problems", "Ipopt median ms", "Ipopt p95 ms",
                     f"fast median ms (up to {threads} threads, as many as cores are free)",
                     "fast p95 ms", "ratio", "fast 1 thread median ms",
                     "ratio 1 thread", "max rel. cost gap", "failures Ipopt / fast"], solver_rows)]
    parts.append(markdown_table(["quadrotors", "real-time factor, compiled engine", "real-time factor, mapped engine (no compiler)"],
                        [[n, f"{q['real_time_factor']:.1f}x", f"{q['real_time_factor_mapped']:.1f}x"]
                         for n, q in report["quadrotors"].items()]))
    parts.append(markdown_table(["robots", "s per MPC cycle", "ms per robot", "mean neighbours"],
                        [[n, f"{c['s_per_cycle']:.4f}", f"{c['per_robot_ms']:.3f}", f"{c['mean_neighbours']:.2f}"]
                         for n, c in report["dmpc_cycle"].items()]))
    return "\n\n".join(parts)


def bench_report(quick: bool = False, contention: bool = False, echo: Callable[[str], None] = lambda _: None
                 ) -> tuple[dict, str]:
    """``curvetrack bench``: (the report, its tables as text): the speed figures, or
    (``contention``) the kernels under competing processes."""
    if contention:
        from curvetrack.studies.contention import contention_table, run_contention

        report = {"machine": machine(), "quick": quick, "contention": run_contention(quick=quick, echo=echo)}
        info = report["machine"]
        head = (f"machine: {info.get('cpu', info['machine'])}, {info['cpus']} CPUs, Python {info['python']}; default: up "
                f"to {report['contention']['default_threads_idle']} threads, as many as other processes leave cores free")
        return report, head + "\n\n" + contention_table(report["contention"])
    report = run_bench(quick=quick, echo=echo)
    info = report["machine"]
    head = (f"machine: {info.get('cpu', info['machine'])}, {info['cpus']} CPUs, Python {info['python']}; bench took "
            f"{report['bench_wall_s']:.0f} s")
    return report, head + "\n\n" + bench_table(report)
