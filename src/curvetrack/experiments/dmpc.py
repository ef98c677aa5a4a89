"""The ``"dmpc"`` kind (Sec. 5.2): settings -> built blocks -> the DMPC loop -> metrics, figures, sweeps."""

from __future__ import annotations

import math

from typing import Optional

import numpy as np

from curvetrack.dmpc.blocks import DmpcBlocks, compose
from curvetrack.dmpc.strategy import strategy_for
from curvetrack.experiments.budget import Budget
from curvetrack.experiments.kind import BoxPlot, Column, ConfigurationRow, Experiment, Row, configuration_name, fmt, median, register, share
from curvetrack.experiments.metrics import DmpcMetrics, dmpc_metrics
from curvetrack.mpc.backends import resolve_solver
from curvetrack.scenario.dmpc import DmpcScenario
from curvetrack.sim.dmpc import DmpcTrace, simulate_dmpc

__all__ = ["DMPC", "DmpcExperiment", "DmpcTrial", "DmpcConfiguration"]


class DmpcTrial(Row):
    """A DMPC trial's row of a sweep's results.csv."""

    collisions: int
    min_pair_distance: Optional[float] = None
    W_final: Optional[float] = None
    robots_off_curve: int = 0
    collisions_at_cycles: int = 0
    time_to_W_below_1: Optional[float] = None
    compute_ms_per_robot_cycle: Optional[float] = None
    solves: int = 0
    solver_failures: int = 0
    solve_time_median_ms: Optional[float] = None
    solve_time_p95_ms: Optional[float] = None
    wall_time_s: float = 0.0
    messages_sent: int = 0
    messages_lost: int = 0
    safety_interventions: int = 0
    safety_infeasible: int = 0
    safety_steps: int = 0
    obstacle_collisions: int = 0
    min_obstacle_distance: Optional[float] = None
    curve_blocked: Optional[float] = None
    speed_min: Optional[float] = None
    speed_max: Optional[float] = None
    turn_rate_max: Optional[float] = None
    max_curve_distance_final: Optional[float] = None

    @classmethod
    def of(cls, m: DmpcMetrics) -> "DmpcTrial":
        return cls(solve_time_median_ms=m.solve_time_ms.median, solve_time_p95_ms=m.solve_time_ms.p95,
                   **{name: getattr(m, name) for name in cls.model_fields if name in DmpcMetrics.model_fields})


class DmpcConfiguration(ConfigurationRow):
    """A DMPC configuration's row of a sweep's collisions.csv (its trials summed or their median)."""

    W_final_median: Optional[float] = None
    solve_time_median_ms: Optional[float] = None
    solver_failures: int = 0
    messages_sent: int = 0
    messages_lost: int = 0
    safety_interventions: int = 0
    safety_infeasible: int = 0
    safety_steps: int = 0
    trials_with_obstacle_contact: int = 0
    obstacle_collisions: int = 0
    min_obstacle_distance: Optional[float] = None


def _solve_ms(arrays: list[dict]) -> np.ndarray:
    times = [a["solve_time_s"] * 1e3 for a in arrays]
    return np.concatenate(times) if times else np.zeros(0)


class DmpcExperiment(Experiment):
    """Parameterized (distributed) MPC of planar robots on a curve."""

    kind = "dmpc"
    settings = DmpcScenario
    metrics = DmpcMetrics
    trial_row = DmpcTrial
    configuration_row = DmpcConfiguration
    figures = "plot_run"
    saved_arrays = ("t", "position", "min_pair_distance", "theta", "W")
    run_columns = (
        Column("run", lambda name, r: name),
        Column("robots", lambda name, r: r.metrics.robots),
        Column("dynamics", lambda name, r: r.scenario["robots"]["dynamics"]),
        Column("mode", lambda name, r: r.metrics.mode),
        Column("avoidance", lambda name, r: r.scenario["mpc"]["avoidance"]),
        Column("noise dB", lambda name, r: fmt(r.scenario["noise"]["power_db"], "g")),
        Column("collisions", lambda name, r: r.metrics.collisions),
        Column("min dist [m]", lambda name, r: fmt(r.metrics.min_pair_distance, ".3f")),
        Column("W(t_f)", lambda name, r: fmt(r.metrics.W_final, ".3g")),
        Column("solves", lambda name, r: r.metrics.solves),
        Column("failures", lambda name, r: r.metrics.solver_failures),
        Column("median solve [ms]", lambda name, r: fmt(r.metrics.solve_time_ms.median, ".2f")),
        Column("mean solve w/o 1st cycle [ms]", lambda name, r: fmt(r.metrics.solve_time_ms_after_first_cycle.mean, ".2f")),
        Column("max solve [ms]", lambda name, r: fmt(r.metrics.solve_time_ms.max, ".1f")),
        Column("loop wall [s]", lambda name, r: fmt(r.metrics.wall_time_s, ".1f")),
    )
    configuration_columns = (
        Column("configuration", lambda r: configuration_name(r.configuration)),
        Column("trials with a collision", lambda r: f"{r.trials_with_collision}/{r.trials_done}"),
        Column("colliding pairs", lambda r: r.colliding_pairs),
        Column("median W(t_f)", lambda r: fmt(r.W_final_median, ".3g")),
        Column("median local solve [ms]", lambda r: fmt(r.solve_time_median_ms, ".2f")),
        Column("solver failures", lambda r: r.solver_failures),
        Column("messages lost", lambda r: share(r.messages_lost, r.messages_sent)),
        Column("safety interventions", lambda r: share(r.safety_interventions, r.safety_steps)),
        Column("safety infeasible", lambda r: r.safety_infeasible if r.safety_steps else "-"),
        Column("trials touching an obstacle", lambda r: f"{r.trials_with_obstacle_contact}/{r.trials_done}"
               if r.min_obstacle_distance is not None else "-"),
    )
    sweep_boxes = (
        BoxPlot("W_final", "W(t_f)", lambda rows, arrays: np.array([r.W_final for r in rows], dtype=float)),
        BoxPlot("collisions", "colliding pairs per trial", lambda rows, arrays: np.array([r.collisions for r in rows]),
                log=False),
        BoxPlot("solve_time", "local solve time [ms]", lambda rows, arrays: _solve_ms(arrays)),
    )

    def preflight(self, scenario: DmpcScenario) -> list[str]:
        if scenario.mpc.solver == "fast":
            from curvetrack.mpc.fast import require_sources

            require_sources()
        warning = resolve_solver(scenario.mpc.solver)[1]
        warnings = [warning] if warning else []
        network, mpc = scenario.network, scenario.mpc
        deadline = network.round_deadline if network.round_deadline is not None else mpc.dt / (2 * mpc.admm_iterations + 1)
        robots = scenario.robots
        if robots.dynamics == "unicycle" and robots.min_speed > 0 and scenario.safety.active:
            warnings.append(f"safety.filter: robots that cannot fly slower than {robots.min_speed:g} m/s keep the "
                            "barrier only while their speed and turn limits do not bind (docs/explanation/unicycles.md)")
        room = scenario.stopping_room()
        if room is not None:
            from curvetrack.safety.barrier import stopping_distance
            from curvetrack.safety.filter import default_bounds

            kept, tau, a_max = room
            speed = default_bounds(mpc.theta_max, robots.kv)[0] * math.sqrt(2)  # |v| with each component at its bound
            need = kept + 2 * stopping_distance(speed, a_max, tau)
            reach = scenario.safety.reach(robots.range)
            if need > reach:
                warnings.append(f"safety.barrier: two robots closing at full speed need {need:.3g} m to stop, more than "
                                f"the {reach:g} m the filter sees: it guarantees the margin only where they meet slower "
                                "(docs/explanation/safety.md)")
        if network.delay - network.jitter > deadline:
            warnings.append(f"network.delay: every message is later than the round deadline ({deadline:g} s): all are "
                            "lost")
        return warnings

    def estimate(self, scenario: DmpcScenario) -> Budget:
        """Memory: the recorded states (T x N), the solve log (a record per local solve) and the
        built problems (the centralized one grows with the robot pairs); time: the solves at the
        backend's typical cost (docs/reference/limits.md)."""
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

    def measure(self, scenario: DmpcScenario, trace: DmpcTrace) -> DmpcMetrics:
        return dmpc_metrics(trace, scenario.duration, resolve_solver(scenario.mpc.solver)[0], scenario.mpc.mode,
                            scenario.mpc.solver)

    def arrays(self, trace: DmpcTrace) -> dict:
        arrays = {"t": trace.t, "position": trace.position, "velocity": trace.velocity, "theta": trace.theta,
                  "W": trace.W, "min_pair_distance": trace.min_pair_distance, "neighbour_count": trace.neighbour_counts,
                  "messages_lost": trace.messages_lost}
        if len(trace.obstacle_closest):  # with obstacles: per sample, the closest centre-to-surface distance
            arrays.update(min_obstacle_distance=trace.min_obstacle_distance, curve_blocked=trace.curve_blocked)
        if trace.heading is not None:  # unicycles: (T, N) [rad]
            arrays["heading"] = trace.heading
        return arrays

    def solves(self, trace: DmpcTrace) -> dict:
        return {"cycle": trace.solve_cycle, "robot": trace.solve_robot, "iteration": trace.solve_iteration,
                "time_s": trace.solve_time_s, "success": trace.solve_success}

    def resolved(self, scenario: DmpcScenario, config: DmpcBlocks) -> dict:
        return {"curve_expr": scenario.curve.text, "initial_positions": config.initial_positions.tolist(),
                "eps_e": config.ocp.avoidance.eps_e, "noise_sigma_m": config.noise_sigma}

    def summary(self, m: DmpcMetrics) -> str:
        median_ms = m.solve_time_ms.median
        closest = fmt(m.min_pair_distance, ".3f") + (" m" if m.min_pair_distance is not None else "")
        solves = f"{m.solves} solves" + (f" (median {median_ms:.2f} ms, failures {m.solver_failures})"
                                         if median_ms is not None else "")
        solver = m.solver + (" [auto]" if m.solver_requested == "auto" else "")
        network = ""
        if m.messages_sent:
            dead = sum(1 for t in m.presumed_dead if t is not None)
            network = f", messages lost {share(m.messages_lost, m.messages_sent)}, presumed dead {dead}"
        safety = ""
        if m.safety_steps:
            safety = (f", safety filter changed {share(m.safety_interventions, m.safety_steps)} of commands "
                      f"({m.safety_infeasible} infeasible)")
        obstacles = ""
        if m.speed_max is not None:
            obstacles += (f", speed {m.speed_min:.3g}-{m.speed_max:.3g} m/s, turn rate up to {m.turn_rate_max:.3g} "
                          "rad/s")
        if m.min_obstacle_distance is not None:
            obstacles += (f", obstacle contacts {m.obstacle_collisions} (closest {m.min_obstacle_distance:.3f} m centre to "
                         f"surface), curve blocked {100 * m.curve_blocked:.0f} %")
        return (f"{m.robots} robots, {m.duration:g} s ({m.mode}, {solver}): collisions {m.collisions}, "
                f"min pair distance {closest}, W(t_f) {fmt(m.W_final, '.4g')}, {solves}{network}{safety}{obstacles}, "
                f"loop wall time {m.wall_time_s:.1f} s")

    def trial_arrays(self, result) -> dict:
        return {"solve_time_s": result.solves["time_s"], "solve_success": result.solves["success"], "t": result.t,
                "W": result.W}

    def summarise(self, rows: list[DmpcTrial], arrays: list[dict]) -> dict:
        times = _solve_ms(arrays)
        return {
            "trials_with_collision": sum(1 for r in rows if r.collisions > 0),
            "colliding_pairs": sum(r.collisions for r in rows),
            "W_final_median": median(r.W_final for r in rows),
            "solve_time_median_ms": float(np.median(times)) if len(times) else None,
            **{key: sum(getattr(r, key) for r in rows) for key in ("solver_failures", "messages_sent", "messages_lost",
                                                                 "safety_interventions", "safety_infeasible",
                                                                 "safety_steps", "obstacle_collisions")},
            "trials_with_obstacle_contact": sum(1 for r in rows if r.obstacle_collisions > 0),
            "min_obstacle_distance": min((r.min_obstacle_distance for r in rows if r.min_obstacle_distance is not None),
                                         default=None),
        }


DMPC = register(DmpcExperiment())
