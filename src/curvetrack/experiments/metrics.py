"""Metrics of a run, as written to ``metrics.json``: the DMPC's, and the solve-time percentiles."""

from __future__ import annotations

import numpy as np

from curvetrack.sim.dmpc import DmpcTrace

__all__ = ["dmpc_metrics", "percentiles_ms", "OFF_CURVE"]

# A robot is "off the curve" at t_f when its term of W(t_f) is alpha^2 >= OFF_CURVE (|alpha| >= 0.1),
# so that W(t_f) < OFF_CURVE means every robot is on it.
OFF_CURVE = 0.01


def percentiles_ms(times_s: np.ndarray) -> dict[str, float | None]:
    if len(times_s) == 0:
        return {"median": None, "p95": None, "max": None, "mean": None}
    ms = np.asarray(times_s) * 1e3
    return {
        "median": float(np.median(ms)),
        "p95": float(np.percentile(ms, 95)),
        "max": float(np.max(ms)),
        "mean": float(np.mean(ms)),
    }


def dmpc_metrics(trace: DmpcTrace, duration: float, solver: str, mode: str) -> dict:
    """The contract of ``metrics.json`` (keys users' scripts rely on are listed in the README)."""
    failures = int(np.count_nonzero(~trace.solve_success))
    # The first cycle's solve is cold (no warm start); the dissertation reports averages without it.
    warm = trace.solve_cycle > 0
    simulated = float(trace.t[-1])
    return {
        "collisions": len(trace.collision_pairs),
        "collision_pairs": [list(pair) for pair in trace.collision_pairs],
        "first_contact_s": trace.first_contact_s,
        # the pairs in contact at some cycle sample t = k dt: what a check at the control steps
        # alone would count (the collisions above are checked at every integration sub-step)
        "collisions_at_cycles": len(trace.cycle_collision_pairs),
        # over every integration sub-step; null with a single robot (no pair)
        "min_pair_distance": trace.closest_pair_distance,
        "W_initial": float(trace.W[0]),
        "W_final": float(trace.W[-1]),
        "robots_off_curve": int(np.count_nonzero(~(np.asarray(trace.alpha_final) ** 2 < OFF_CURVE))),
        # the first sample at which W < 1 [s]; null if W never fell below 1
        "time_to_W_below_1": _first_below(trace.t, trace.W, 1.0),
        "duration": simulated if trace.interrupted else float(duration),
        "duration_requested": float(duration),
        "interrupted": bool(trace.interrupted),
        "cycles": int(len(trace.t) - 1),
        "robots": int(trace.position.shape[1]),
        "mode": mode,
        "solver": solver,
        "wall_time_s": float(trace.wall_time_s),
        "real_time_factor": simulated / float(trace.wall_time_s) if trace.wall_time_s > 0 else None,
        "solves": int(len(trace.solve_time_s)),
        "solver_failures": failures,
        "fallbacks": int(trace.fallbacks),
        # robots x cycles held in place because the field was not finite on their way
        "field_fallbacks": int(trace.field_fallbacks),
        "solve_time_ms": percentiles_ms(trace.solve_time_s),
        "solve_time_ms_after_first_cycle": percentiles_ms(trace.solve_time_s[warm]),
        "solve_time_is_batch_average": bool(trace.solve_batched),
        "solver_statuses": {status: trace.solve_status.count(status) for status in sorted(set(trace.solve_status))},
        # wall time of whole controller cycles (DmpcController.step), the first one included
        "cycle_time_ms": {key: value for key, value in percentiles_ms(trace.cycle_time_s).items() if key != "mean"},
        "budget_stops": int(trace.budget_stops),
        "neighbours_truncated": int(trace.neighbours_truncated),
        "build_time_s": float(trace.build_time_s),
        # the communication model (docs/network.md): messages sent, and those lost (dropped or late)
        "messages_sent": int(trace.messages_sent),
        "messages_lost": int(trace.messages_lost.sum()),
        # per robot: when a neighbour first presumed it dead [s], null if none did
        "presumed_dead": [None if not np.isfinite(t) else float(t) for t in trace.presumed_dead],
        # the safety filter (docs/safety.md), over robot-substeps: commands it changed, infeasible
        # ones (braked at the bound; counted in both), and how many it filtered (0: no filter)
        "safety_interventions": int(trace.safety_interventions),
        "safety_infeasible": int(trace.safety_infeasible),
        "safety_steps": int(trace.safety_steps),
        "safety_time_s": float(trace.safety_time_s),
        # what choosing the commands costs: the controller's cycles and the safety filter, per
        # robot per cycle [ms] (the plant's integration and the records left out)
        "compute_ms_per_robot_cycle": _per_robot_cycle(trace),
    }


def _first_below(t: np.ndarray, values: np.ndarray, level: float) -> float | None:
    below = np.nonzero(np.asarray(values) < level)[0]
    return float(t[below[0]]) if len(below) else None


def _per_robot_cycle(trace: DmpcTrace) -> float | None:
    cycles, robots = len(trace.t) - 1, trace.position.shape[1]
    if cycles <= 0 or robots == 0:
        return None
    return 1e3 * (float(np.sum(trace.cycle_time_s)) + float(trace.safety_time_s)) / (cycles * robots)
