"""What a run measures, typed: ``metrics.json`` of each kind as a model read by attribute.

:class:`DmpcMetrics` (``kind = "dmpc"``), :class:`CascadeMetrics` and :class:`TrackingMetrics`
(the quadrotor kinds) share :class:`Metrics`: collisions, the closest pair, the duration, the
loop's wall time, the safety filter's counts. Each is built from its trace here
(:func:`dmpc_metrics`, :func:`quad_metrics`), saved as ``metrics.json`` by :meth:`Metrics.to_json`
(every key users' scripts read is kept, docs/reference/outputs.md) and loaded back with
:meth:`Metrics.from_json`, which checks every value's type. ``metrics["key"]`` still reads a
value, for scripts written against the dictionary.
"""

from __future__ import annotations

import json
from typing import Annotated, Any, ClassVar, Optional

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from curvetrack.params import Name

__all__ = ["Metrics", "DmpcMetrics", "QuadMetrics", "CascadeMetrics", "TrackingMetrics", "Spread", "Percentiles",
           "dmpc_metrics", "quad_metrics", "lost_times", "percentiles_ms", "metrics_type", "OFF_CURVE"]

# A robot is "off the curve" at t_f when its term of W(t_f) is alpha^2 >= OFF_CURVE (|alpha| >= 0.1),
# so that W(t_f) < OFF_CURVE means every robot is on it.
OFF_CURVE = 0.01


# "i-j": a pair of robots (or a robot and an obstacle), the keys of first_contact_s
PairKey = Annotated[str, Field(pattern=r"^[0-9]{1,9}-[0-9]{1,9}$")]
Pair = tuple[Annotated[int, Field(ge=0)], Annotated[int, Field(ge=0)]]


class _Record(BaseModel):
    model_config = ConfigDict(extra="ignore", frozen=True)

    def __getitem__(self, key: str) -> Any:
        """``metrics["collisions"]``: the value of a key of metrics.json (as attribute access)."""
        try:
            return getattr(self, key)
        except AttributeError:
            raise KeyError(key) from None

    def get(self, key: str, default: Any = None) -> Any:
        return getattr(self, key, default)


class Spread(_Record):
    """Times [ms]: median, 95th percentile, largest (None: nothing was timed)."""

    median: Optional[float] = None
    p95: Optional[float] = None
    max: Optional[float] = None


class Percentiles(Spread):
    """:class:`Spread` and the mean."""

    mean: Optional[float] = None


def percentiles_ms(times_s) -> dict[str, float | None]:
    """Median, 95th percentile, largest and mean of ``times_s`` [s], in ms (None when empty)."""
    if len(times_s) == 0:
        return {"median": None, "p95": None, "max": None, "mean": None}
    ms = np.asarray(times_s) * 1e3
    return {"median": float(np.median(ms)), "p95": float(np.percentile(ms, 95)), "max": float(np.max(ms)),
            "mean": float(np.mean(ms))}


class Metrics(_Record):
    """What every kind measures (metrics.json)."""

    kind: ClassVar[str] = ""
    collisions: int  # pairs ever closer than r_i + r_j, at any integration step
    collision_pairs: list[Pair] = []  # those pairs (i < j), sorted
    first_contact_s: dict[PairKey, float] = {}  # "i-j" -> the time of its first contact
    min_pair_distance: Optional[float] = None  # the closest two robots came [m]; None below two robots
    min_margin: Optional[float] = None  # that, minus the contact distance r_i + r_j [m]: negative, they touched
    duration: float  # simulated [s] (less than requested when interrupted)
    duration_requested: float
    interrupted: bool = False
    robots: int
    wall_time_s: float  # the loop's
    real_time_factor: Optional[float] = None  # simulated seconds per wall second
    field_fallbacks: int = 0  # robot-steps held in place because the field was not finite on their way
    # the safety filter (docs/explanation/safety.md): commands it changed, infeasible ones (braked at the
    # bound; counted in both), and how many it filtered (0: no filter)
    safety_interventions: int = 0
    safety_infeasible: int = 0
    safety_steps: int = 0
    # obstacles (docs/explanation/obstacles.md), checked at every integration step: (robot, obstacle)
    # pairs ever in contact (a robot's centre closer than its radius to the surface, or inside), the
    # closest a robot's centre came to an obstacle's surface [m] (None: no obstacles) overall and per
    # obstacle, and the share of the curve a robot on it could not occupy (mean over the samples, and
    # the largest)
    obstacle_collisions: int = 0
    obstacle_collision_pairs: list[Pair] = []
    obstacle_first_contact_s: dict[PairKey, float] = {}
    min_obstacle_distance: Optional[float] = None
    min_obstacle_distance_per_obstacle: list[Optional[float]] = []
    curve_blocked: Optional[float] = None
    curve_blocked_max: Optional[float] = None

    def to_json(self) -> dict:
        """metrics.json (non-finite floats as they are; the writer makes them null)."""
        return self.model_dump(mode="python")

    @classmethod
    def from_json(cls, data: dict) -> "Metrics":
        """A metrics.json read back, strictly: a value of the wrong type (a string where a count
        or a pair's index belongs, "1" for 1), a pair key that is not "i-j", text with control
        characters: pydantic's ValidationError (a run directory is untrusted input)."""
        return cls.model_validate_json(json.dumps(data), strict=True)


class DmpcMetrics(Metrics):
    """metrics.json of a ``kind = "dmpc"`` run."""

    kind: ClassVar[str] = "dmpc"
    # the pairs in contact at some cycle sample t = k dt: what a check at the control steps alone would count
    collisions_at_cycles: int = 0
    W_initial: Optional[float] = None  # (5.7) on the true positions; None: not finite
    W_final: Optional[float] = None
    robots_off_curve: int = 0  # robots with alpha^2 >= OFF_CURVE at t_f
    # the farthest any robot is from the curve at t_f, to first order |alpha| / |grad alpha| [m]
    max_curve_distance_final: Optional[float] = None
    time_to_W_below_1: Optional[float] = None  # the first sample with W < 1 [s]; None: never
    cycles: int = 0
    mode: Name = "distributed"
    solver: Name = "ipopt"
    solver_requested: Name = "auto"
    solves: int = 0
    solver_failures: int = 0
    fallbacks: int = 0  # robots x cycles that kept their last theta (no solve succeeded)
    solve_time_ms: Percentiles = Percentiles()
    # the first cycle's solve is cold (no warm start); the dissertation reports averages without it
    solve_time_ms_after_first_cycle: Percentiles = Percentiles()
    solve_time_is_batch_average: bool = False
    solver_statuses: dict[str, int] = {}
    cycle_time_ms: Spread = Spread()  # whole controller cycles, the first one included
    budget_stops: int = 0
    neighbours_truncated: int = 0
    build_time_s: float = 0.0
    # the communication model (docs/explanation/network.md): messages sent, and those lost (dropped or late)
    messages_sent: int = 0
    messages_lost: int = 0
    presumed_dead: list[Optional[float]] = []  # per robot: when a neighbour first presumed it dead [s]
    safety_time_s: float = 0.0
    # what choosing the commands costs: the controller's cycles and the safety filter, per robot per
    # cycle [ms] (the plant's integration and the records left out)
    compute_ms_per_robot_cycle: Optional[float] = None
    # unicycles (robots.dynamics = "unicycle"): the extremes of the commands (v, omega) taken at every
    # integration sub-step, and the sub-steps' commands outside the limits (None: not unicycles)
    speed_min: Optional[float] = None
    speed_max: Optional[float] = None
    turn_rate_max: Optional[float] = None


class QuadMetrics(Metrics):
    """What the two quadrotor kinds share."""

    robust: bool = True
    acceleration: Name = "model"
    engine: Name = ""
    rotor_saturated_steps: list[int] = []  # per vehicle: plant steps with a rotor at a limit
    reference_fallbacks: int = 0
    controller_fallbacks: int = 0
    diverged_at_s: Optional[float] = None  # a vehicle's state became non-finite (the run stopped)
    lost: list[Optional[float]] = []  # per vehicle: when it was lost [s]
    lost_vehicles: int = 0
    lost_error_m: float = 10.0

    def to_json(self) -> dict:
        data = {"kind": self.kind, **super().to_json()}
        # the key of earlier versions, kept for the scripts that read it: collision_pairs
        data["colliding_pairs"] = data["collision_pairs"]
        return data


class CascadeMetrics(QuadMetrics):
    """metrics.json of a ``kind = "cascade"`` run."""

    kind: ClassVar[str] = "cascade"
    W_final: Optional[float] = None  # (3.12)
    W_max: Optional[float] = None
    W_excluded_final: int = 0  # vehicles left out of W(t_f): their alpha is not finite there


class TrackingMetrics(QuadMetrics):
    """metrics.json of a ``kind = "tracking"`` run: the errors against the reference, over the
    whole run and after ``steady_from_s``."""

    kind: ClassVar[str] = "tracking"
    rms_position_error_m: Optional[float] = None
    max_position_error_m: Optional[float] = None
    rms_position_error_axis_m: list[float] = []
    rms_position_error_steady_m: Optional[float] = None
    steady_from_s: float = 10.0
    rms_yaw_error_rad: Optional[float] = None


_TYPES = {model.kind: model for model in (DmpcMetrics, CascadeMetrics, TrackingMetrics)}


def metrics_type(kind: str) -> type[Metrics]:
    """The metrics model of a scenario kind."""
    return _TYPES[kind]


# -- building them from traces -------------------------------------------------------------------
def _finite_max(values) -> float | None:
    """The largest of ``values`` (None when there are none or one is not finite)."""
    if values is None or not len(values) or not np.all(np.isfinite(values)):
        return None
    return float(np.max(values))


def _first_below(t: np.ndarray, values: np.ndarray, level: float) -> float | None:
    below = np.nonzero(np.asarray(values) < level)[0]
    return float(t[below[0]]) if len(below) else None


def _per_robot_cycle(trace) -> float | None:
    cycles, robots = len(trace.t) - 1, trace.position.shape[1]
    if cycles <= 0 or robots == 0:
        return None
    return 1e3 * (float(np.sum(trace.cycle_time_s)) + float(trace.safety_time_s)) / (cycles * robots)


def _shared(trace, duration: float, simulated: float) -> dict:
    """What every kind takes from its trace."""
    return {"collisions": len(trace.collision_pairs), "collision_pairs": [tuple(map(int, p)) for p in trace.collision_pairs],
            "first_contact_s": trace.first_contact_s, "min_pair_distance": trace.closest_pair_distance,
            "min_margin": trace.min_margin,
            "duration_requested": float(duration), "interrupted": bool(trace.interrupted),
            "robots": trace.robots, "wall_time_s": float(trace.wall_time_s),
            "real_time_factor": simulated / float(trace.wall_time_s) if trace.wall_time_s > 0 else None,
            "field_fallbacks": int(trace.field_fallbacks), "safety_interventions": int(trace.safety_interventions),
            "safety_infeasible": int(trace.safety_infeasible), "safety_steps": int(trace.safety_steps),
            **_obstacle_metrics(trace)}


def _obstacle_metrics(trace) -> dict:
    """The obstacle keys of a trace (nothing without obstacles)."""
    closest = np.asarray(getattr(trace, "obstacle_closest", np.zeros(0)), dtype=float)
    if not len(closest):
        return {}
    pairs = [tuple(map(int, p)) for p in trace.obstacle_collision_pairs]
    finite = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731
    blocked = getattr(trace, "curve_blocked", None)
    blocked = None if blocked is None or not len(blocked) else np.asarray(blocked, dtype=float)
    return {"obstacle_collisions": len(pairs), "obstacle_collision_pairs": pairs,
            "obstacle_first_contact_s": dict(trace.obstacle_first_contact_s),
            "min_obstacle_distance": finite(closest.min()),
            "min_obstacle_distance_per_obstacle": [finite(v) for v in closest],
            "curve_blocked": None if blocked is None else float(np.mean(blocked)),
            "curve_blocked_max": None if blocked is None else float(np.max(blocked))}


def dmpc_metrics(trace, duration: float, solver: str, mode: str, solver_requested: str) -> DmpcMetrics:
    """The metrics of a DMPC trace (:class:`~curvetrack.sim.dmpc.DmpcTrace`)."""
    warm = trace.solve_cycle > 0
    simulated = float(trace.t[-1])
    return DmpcMetrics(
        **_shared(trace, duration, simulated),
        collisions_at_cycles=len(trace.cycle_collision_pairs),
        W_initial=float(trace.W[0]), W_final=float(trace.W[-1]),
        robots_off_curve=int(np.count_nonzero(~(np.asarray(trace.alpha_final) ** 2 < OFF_CURVE))),
        max_curve_distance_final=_finite_max(getattr(trace, "curve_distance_final", None)),
        time_to_W_below_1=_first_below(trace.t, trace.W, 1.0),
        duration=simulated if trace.interrupted else float(duration), cycles=int(len(trace.t) - 1),
        mode=mode, solver=solver, solver_requested=solver_requested,
        solves=int(len(trace.solve_time_s)), solver_failures=int(np.count_nonzero(~trace.solve_success)),
        fallbacks=int(trace.fallbacks), solve_time_ms=percentiles_ms(trace.solve_time_s),
        solve_time_ms_after_first_cycle=percentiles_ms(trace.solve_time_s[warm]),
        solve_time_is_batch_average=bool(trace.solve_batched),
        solver_statuses={status: trace.solve_status.count(status) for status in sorted(set(trace.solve_status))},
        cycle_time_ms={key: value for key, value in percentiles_ms(trace.cycle_time_s).items() if key != "mean"},
        budget_stops=int(trace.budget_stops), neighbours_truncated=int(trace.neighbours_truncated),
        build_time_s=float(trace.build_time_s), messages_sent=int(trace.messages_sent),
        messages_lost=int(trace.messages_lost.sum()),
        presumed_dead=[None if not np.isfinite(t) else float(t) for t in trace.presumed_dead],
        safety_time_s=float(trace.safety_time_s), compute_ms_per_robot_cycle=_per_robot_cycle(trace),
        speed_min=trace.speed_min, speed_max=trace.speed_max, turn_rate_max=trace.turn_rate_max,
    )


def lost_times(trace, lost_error: float) -> list[Optional[float]]:
    """Per vehicle, the first sample time at which its position error exceeds ``lost_error`` [m]
    or it is tilted past 90 degrees (body z below the horizon: R33 = cos(phi) cos(theta) < 0),
    or the period in which its state became non-finite (the run stopped); None if never."""
    out: list[Optional[float]] = [None] * trace.robots
    if len(trace.t):
        error = np.linalg.norm(trace.position - trace.reference_position, axis=-1)  # (K, N)
        upside_down = np.cos(trace.euler[..., 0]) * np.cos(trace.euler[..., 1]) < 0
        bad = (error > lost_error) | upside_down
        for i in np.nonzero(bad.any(axis=0))[0]:
            out[i] = float(trace.t[np.argmax(bad[:, i])])
    for i in trace.diverged:
        out[i] = trace.diverged_at if out[i] is None else min(out[i], trace.diverged_at)
    return out


def quad_metrics(trace, scenario) -> QuadMetrics:
    """The metrics of a cascade or tracking trace (:class:`~curvetrack.sim.cascade.CascadeTrace`)
    of ``scenario``."""
    simulated = float(trace.t[-1]) if len(trace.t) else 0.0
    lost = lost_times(trace, scenario.simulation.lost_error)
    shared = {**_shared(trace, scenario.duration, simulated), "duration": simulated,
              "min_pair_distance": trace.closest_pair_distance if trace.robots > 1 else None,
              "min_margin": trace.min_margin if trace.robots > 1 else None,
              "real_time_factor": simulated / trace.wall_time_s if len(trace.t) and trace.wall_time_s > 0 else None,
              "robust": scenario.controller.robust, "acceleration": scenario.controller.acceleration,
              "engine": trace.engine, "rotor_saturated_steps": [int(v) for v in trace.rotor_saturated],
              "reference_fallbacks": trace.reference_fallbacks, "controller_fallbacks": trace.controller_fallbacks,
              "diverged_at_s": trace.diverged_at, "lost": lost, "lost_vehicles": sum(1 for t in lost if t is not None),
              "lost_error_m": scenario.simulation.lost_error}
    if scenario.kind == "tracking":
        return TrackingMetrics(**shared, **_tracking_errors(trace, scenario.simulation.transient))
    squares = trace.alpha[-1] ** 2 if trace.W is not None else None
    return CascadeMetrics(**shared, **({} if trace.W is None else {
        "W_final": float(trace.W[-1]), "W_max": float(np.max(trace.W)),
        "W_excluded_final": int(np.count_nonzero(~np.all(np.isfinite(squares), axis=-1)))}))


def _tracking_errors(trace, transient: float) -> dict:
    """The errors of a tracking run: against the reference, whole run and after ``transient`` [s]."""
    if not len(trace.t):
        return {}
    error = trace.position - trace.reference_position
    norm = np.linalg.norm(error, axis=-1)
    steady = trace.t >= transient
    yaw_error = np.angle(np.exp(1j * (trace.euler[..., 2] - trace.reference_yaw)))
    return {
        "rms_position_error_m": float(np.sqrt(np.mean(norm**2))),
        "max_position_error_m": float(np.max(norm)),
        "rms_position_error_axis_m": [float(v) for v in np.sqrt(np.mean(error**2, axis=(0, 1)))],
        "rms_position_error_steady_m": float(np.sqrt(np.mean(norm[steady] ** 2))) if steady.any() else None,
        "steady_from_s": transient,
        "rms_yaw_error_rad": float(np.sqrt(np.mean(yaw_error**2))),
    }
