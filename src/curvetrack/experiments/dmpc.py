"""The ``"dmpc"`` kind (Sec. 5.2): settings -> built blocks -> the DMPC loop -> metrics, figures, sweeps."""

from __future__ import annotations

import numpy as np

from curvetrack.dmpc.blocks import DmpcBlocks, compose
from curvetrack.dmpc.strategy import strategy_for
from curvetrack.experiments.budget import Budget
from curvetrack.experiments.kind import CONFIGURATION, BoxPlot, Column, Experiment, fmt, median, number, register, trials_with
from curvetrack.experiments.metrics import dmpc_metrics
from curvetrack.mpc.backends import resolve_solver
from curvetrack.scenario.dmpc import DmpcScenario
from curvetrack.sim.dmpc import DmpcTrace, simulate_dmpc

__all__ = ["DMPC", "DmpcExperiment"]


def _share(part, whole) -> str:
    """part / whole as a percentage (values from a results row: numbers or their text), "-" if none."""
    try:
        part, whole = float(part), float(whole)
    except (TypeError, ValueError):
        return "-"
    return f"{part / whole:.1%}" if whole > 0 else "-"


class DmpcExperiment(Experiment):
    """Parameterized (distributed) MPC of planar robots on a curve."""

    kind = "dmpc"
    settings = DmpcScenario
    figures = "plot_run"
    saved_arrays = ("t", "position", "min_pair_distance", "theta", "W")
    report_columns = (
        ("run", lambda n, s, m: n),
        ("robots", lambda n, s, m: m["robots"]),
        ("dynamics", lambda n, s, m: s["robots"]["dynamics"]),
        ("mode", lambda n, s, m: m["mode"]),
        ("avoidance", lambda n, s, m: s["mpc"]["avoidance"]),
        ("noise dB", lambda n, s, m: "-" if s["noise"]["power_db"] is None else f"{s['noise']['power_db']:g}"),
        ("collisions", lambda n, s, m: m["collisions"]),
        ("min dist [m]", lambda n, s, m: fmt(m["min_pair_distance"], ".3f")),
        ("W(t_f)", lambda n, s, m: f"{m['W_final']:.3g}"),
        ("solves", lambda n, s, m: m["solves"]),
        ("failures", lambda n, s, m: m["solver_failures"]),
        ("median solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['median']:.2f}"),
        ("mean solve w/o 1st cycle [ms]", lambda n, s, m: f"{m['solve_time_ms_after_first_cycle']['mean']:.2f}"),
        ("max solve [ms]", lambda n, s, m: f"{m['solve_time_ms']['max']:.1f}"),
        ("loop wall [s]", lambda n, s, m: f"{m['wall_time_s']:.1f}"),
    )
    sweep_report = (
        CONFIGURATION,
        trials_with("trials_with_collision", "trials with a collision"),
        ("colliding pairs", lambda r: r["colliding_pairs"]),
        ("median W(t_f)", lambda r: number(r["W_final_median"], ".3g")),
        ("median local solve [ms]", lambda r: number(r["solve_time_median_ms"], ".2f")),
        ("solver failures", lambda r: r["solver_failures"]),
        ("messages lost", lambda r: _share(r.get("messages_lost"), r.get("messages_sent"))),
        ("safety interventions", lambda r: _share(r.get("safety_interventions"), r.get("safety_steps"))),
        ("safety infeasible", lambda r: r.get("safety_infeasible", 0) if r.get("safety_steps") else "-"),
    )
    sweep_boxes = (
        BoxPlot("W_final", "W(t_f)", lambda rows, arrays: np.array([r["W_final"] for r in rows])),
        BoxPlot("collisions", "colliding pairs per trial", lambda rows, arrays: np.array([r["collisions"] for r in rows]),
                log=False),
        BoxPlot("solve_time", "local solve time [ms]",
                lambda rows, arrays: np.concatenate([a["solve_time_s"] * 1e3 for a in arrays])),
    )

    def preflight(self, scenario: DmpcScenario) -> list[str]:
        if scenario.mpc.solver == "fast":
            from curvetrack.mpc.fast import require_sources

            require_sources()
        warning = resolve_solver(scenario.mpc.solver)[1]
        warnings = [warning] if warning else []
        network, mpc = scenario.network, scenario.mpc
        deadline = network.round_deadline if network.round_deadline is not None else mpc.dt / (2 * mpc.admm_iterations + 1)
        if network.delay - network.jitter > deadline:
            warnings.append(f"network.delay: every message is later than the round deadline ({deadline:g} s): all are "
                            "lost")
        return warnings

    def estimate(self, scenario: DmpcScenario) -> Budget:
        """Memory: the recorded states (T x N), the solve log (a record per local solve) and the
        built problems (the centralized one grows with the robot pairs); time: the solves at the
        backend's typical cost (docs/limits.md)."""
        robots, mpc = scenario.robots, scenario.mpc
        n, steps = robots.count, mpc.steps
        cycles = int(round(scenario.duration / mpc.dt))
        solver = resolve_solver(mpc.solver)[0]
        # neighbours a robot can have: those that fit in its range disc 2r apart
        neighbours = int(min(n - 1, 0.91 * ((robots.range + robots.radius) / robots.radius) ** 2))
        cost = strategy_for(mpc.mode).footprint(n, steps, neighbours, solver, mpc.admm_iterations)
        # positions, velocities, theta, counts; kept, returned, saved (measured: 12 robots, 4000 s: 0.46 GB peak)
        recorded = 160.0 * (cycles + 1) * n
        log = 200.0 * cycles * cost.solves_per_cycle
        # the network model's per-pair bookkeeping (N x N states, thetas, counters and temporaries)
        # and its lost-message record (T-1, N); only the distributed mode has one
        lossy = bool(scenario.fault) or not scenario.network.perfect
        network = (250.0 * n * n + 16.0 * cycles * n) if lossy else 0.0
        memory = 2.5e8 + recorded + log + cost.problem_bytes + network
        keys = max((recorded, "duration, robots.count"), (log, "duration, robots.count, mpc.admm_iterations"),
                   (cost.problem_bytes, cost.memory_keys), (network, "robots.count, network"))[1]
        solve = (3e-3 if solver == "ipopt" else 3e-5) * max(steps, 1) / 10 * cost.solve_scale
        seconds = cost.build_seconds + cycles * (cost.solves_per_cycle * solve + 1e-3
                                                 + 2e-6 * n * scenario.simulation.substeps)
        return Budget(memory, seconds, keys, "duration, robots.count, mpc.horizon")

    def build(self, scenario: DmpcScenario) -> DmpcBlocks:
        return compose(scenario)

    def simulate(self, scenario: DmpcScenario, config: DmpcBlocks, progress=None, should_stop=None) -> DmpcTrace:
        return simulate_dmpc(config, progress=progress, should_stop=should_stop)

    def measure(self, scenario: DmpcScenario, trace: DmpcTrace) -> dict:
        metrics = dmpc_metrics(trace, scenario.duration, resolve_solver(scenario.mpc.solver)[0], scenario.mpc.mode)
        metrics["solver_requested"] = scenario.mpc.solver
        return metrics

    def arrays(self, trace: DmpcTrace) -> dict:
        return {"t": trace.t, "position": trace.position, "velocity": trace.velocity, "theta": trace.theta,
                "W": trace.W, "min_pair_distance": trace.min_pair_distance, "neighbour_count": trace.neighbour_counts,
                "messages_lost": trace.messages_lost}

    def solves(self, trace: DmpcTrace) -> dict:
        return {"cycle": trace.solve_cycle, "robot": trace.solve_robot, "iteration": trace.solve_iteration,
                "time_s": trace.solve_time_s, "success": trace.solve_success}

    def resolved(self, scenario: DmpcScenario, config: DmpcBlocks) -> dict:
        return {"curve_expr": scenario.curve.text, "initial_positions": config.initial_positions.tolist(),
                "eps_e": config.ocp.avoidance.eps_e, "noise_sigma_m": config.noise_sigma}

    def summary(self, m: dict) -> str:
        median_ms = m.get("solve_time_ms", {}).get("median")
        closest = fmt(m["min_pair_distance"], ".3f") + (" m" if m["min_pair_distance"] is not None else "")
        solves = f"{m['solves']} solves" + (f" (median {median_ms:.2f} ms, failures {m['solver_failures']})"
                                           if median_ms is not None else "")
        solver = m["solver"] + (" [auto]" if m.get("solver_requested") == "auto" else "")
        network = ""
        if m.get("messages_sent"):
            dead = sum(1 for t in m.get("presumed_dead", []) if t is not None)
            network = f", messages lost {_share(m['messages_lost'], m['messages_sent'])}, presumed dead {dead}"
        safety = ""
        if m.get("safety_steps"):
            safety = (f", safety filter changed {_share(m['safety_interventions'], m['safety_steps'])} of commands "
                      f"({m['safety_infeasible']} infeasible)")
        return (f"{m['robots']} robots, {m['duration']:g} s ({m['mode']}, {solver}): collisions {m['collisions']}, "
                f"min pair distance {closest}, W(t_f) {m['W_final']:.4g}, {solves}{network}{safety}, "
                f"loop wall time {m['wall_time_s']:.1f} s")

    def trial_arrays(self, result) -> dict:
        return {"solve_time_s": result.solves["time_s"], "solve_success": result.solves["success"], "t": result.t,
                "W": result.W}

    def sweep_row(self, m: dict) -> dict:
        return {"collisions": m["collisions"], "min_pair_distance": m["min_pair_distance"], "W_final": m["W_final"],
                **{key: m.get(key) for key in ("robots_off_curve", "collisions_at_cycles", "time_to_W_below_1",
                                               "compute_ms_per_robot_cycle")},
                "solves": m["solves"], "solver_failures": m["solver_failures"],
                "solve_time_median_ms": m["solve_time_ms"]["median"], "solve_time_p95_ms": m["solve_time_ms"]["p95"],
                "wall_time_s": m["wall_time_s"], "messages_sent": m.get("messages_sent", 0),
                "messages_lost": m.get("messages_lost", 0), "safety_interventions": m.get("safety_interventions", 0),
                "safety_infeasible": m.get("safety_infeasible", 0), "safety_steps": m.get("safety_steps", 0)}

    def sweep_summary(self, rows: list[dict], arrays: list[dict]) -> dict:
        times = [a["solve_time_s"] * 1e3 for a in arrays]
        return {
            "trials_with_collision": sum(1 for r in rows if r["collisions"] > 0),
            "colliding_pairs": sum(r["collisions"] for r in rows),
            "W_final_median": median(r["W_final"] for r in rows),
            "solve_time_median_ms": float(np.median(np.concatenate(times))) if sum(map(len, times)) else None,
            "solver_failures": sum(r["solver_failures"] for r in rows),
            "messages_sent": sum(r.get("messages_sent", 0) for r in rows),
            "messages_lost": sum(r.get("messages_lost", 0) for r in rows),
            **{key: sum(r.get(key, 0) for r in rows) for key in ("safety_interventions", "safety_infeasible", "safety_steps")},
        }

    def sweep_columns(self) -> tuple[Column, ...]:
        return (Column("collided", lambda r: r["trials_with_collision"]),
                Column("W_final med", lambda r: fmt(r["W_final_median"], ".4g")),
                Column("solve ms med", lambda r: fmt(r["solve_time_median_ms"], ".3f")),
                Column("failures", lambda r: r["solver_failures"]))


DMPC = register(DmpcExperiment())
