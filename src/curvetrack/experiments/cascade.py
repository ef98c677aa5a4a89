"""The ``"cascade"`` and ``"tracking"`` kinds (Sec. 5.1): settings -> plant, controller, guidance ->
the cascade loop -> metrics (with lost vehicles), figures, sweeps."""

from __future__ import annotations

from typing import Optional

import numpy as np

from curvetrack.controllers.backstepping import IntegralBackstepping
from curvetrack.curves.checks import first_non_finite, search_region, zero_set_problem
from curvetrack.curves.spatial import space_curve_from_expressions
from curvetrack.curves.trajectory import reference_from_expressions
from curvetrack.dynamics.disturbance import ForceDisturbance
from curvetrack.dynamics.quadrotor import Quadrotor
from curvetrack.experiments.budget import Budget
from curvetrack.experiments.kind import CONFIGURATION, BoxPlot, Column, Experiment, fmt, median, number, register, trials_with
from curvetrack.fields.cascade import FieldSettings, ModulatedField
from curvetrack.safety import SafetyFilter, SafetySettings
from curvetrack.scenario.cascade import CascadeScenario, QuadScenario, TrackingScenario
from curvetrack.scenario.common import ScenarioError, perturb, sample_positions
from curvetrack.sim.cascade import (
    CascadeConfig,
    CascadeTrace,
    FieldGuidance,
    LoopRates,
    TrajectoryGuidance,
    simulate_cascade,
)
from curvetrack.sim.engines import make_engine

__all__ = ["CASCADE", "TRACKING", "CascadeExperiment", "TrackingExperiment", "build_cascade_config",
           "build_tracking_config", "lost_times", "quad_metrics", "tracking_metrics"]


def _common(scenario: QuadScenario) -> dict:
    """What both kinds' configurations take from the shared tables."""
    plant, gains = scenario.plant, scenario.controller
    return {
        "plant": Quadrotor(plant.true),
        "controller": IntegralBackstepping(gains=gains, params=plant.nominal),
        "duration": scenario.duration,
        "disturbance": ForceDisturbance(scenario.disturbance, scale=scenario.simulation.disturbance_scale),
        "rates": LoopRates.pick(scenario.simulation),
    }


def build_cascade_config(scenario: CascadeScenario) -> CascadeConfig:
    robots = scenario.robots
    rng = np.random.default_rng(scenario.seed)
    if robots.positions is not None:
        positions = np.asarray(robots.positions, dtype=float)
    else:
        positions = sample_positions(rng, robots.count, robots.start_box, robots.separation)
    positions = perturb(rng, positions, robots.start_perturbation)
    curve = space_curve_from_expressions(scenario.curve.alpha1, scenario.curve.alpha2, name=scenario.name)
    check_space_curve(curve, positions, robots.start_box)
    field_law = ModulatedField(curve=curve, settings=FieldSettings.pick(robots))
    safety = None
    if scenario.safety.active:  # the filter of the planar robots, in 3-D on the field's velocities
        bound = scenario.safety.max_speed if scenario.safety.max_speed is not None else robots.v_max
        safety = SafetyFilter(SafetySettings.pick(scenario.safety), radius=robots.radius, comm_range=robots.range,
                              bound=bound, command="velocity", dim=3)
    return CascadeConfig(guidance=FieldGuidance(field_law, len(positions), safety=safety), initial_positions=positions,
                         initial_yaw=robots.yaw, radius=robots.radius, curve=curve, **_common(scenario))


def check_space_curve(curve, positions: np.ndarray, box=None) -> None:
    """Refuse (:class:`ScenarioError`, ``curve.alpha1``) a curve the vehicles cannot be guided to:
    alpha1 constant in x, y; the surfaces, gradients or time derivatives not finite at a start
    (t = 0); or alpha1 with no zero near the starts at t = 0 (the curve is empty there)."""
    if _constant_in_xy(curve):
        raise ScenarioError("curve.alpha1: alpha1 is constant in x and y (its zero set is no cylinder)")
    values = curve.evaluate(positions, 0.0)
    vehicle = first_non_finite(values.alpha, values.gradient, values.dalpha_dt)
    if vehicle is not None:
        where = ", ".join(f"{v:g}" for v in positions[vehicle])
        raise ScenarioError(f"curve.alpha1: the surfaces or their derivatives are not finite at vehicle {vehicle}'s "
                            f"start ({where}) at t = 0")
    region = search_region(positions[:, :2], None if box is None else box[:4])
    problem = zero_set_problem(lambda xy: curve.evaluate(np.column_stack([xy, np.zeros(len(xy))]), 0.0).alpha[:, 0],
                               region)
    if problem:
        raise ScenarioError(f"curve.alpha1: alpha1 at t = 0 {problem}")


def _constant_in_xy(curve) -> bool:
    import casadi as ca

    x, y, z, t = (ca.SX.sym(n) for n in "xyzt")
    alpha1 = curve.alpha1.to_casadi({"x": x, "y": y, "z": z, "t": t})
    return not ca.depends_on(alpha1, ca.vertcat(x, y))


def build_tracking_config(scenario: TrackingScenario) -> CascadeConfig:
    ref, vehicle = scenario.reference, scenario.vehicle
    start = perturb(np.random.default_rng(scenario.seed), np.asarray([vehicle.position], dtype=float),
                    vehicle.start_perturbation)
    trajectory = reference_from_expressions(ref.x, ref.y, ref.z, ref.yaw, start=start[0], start_yaw=vehicle.yaw,
                                            ramp=ref.ramp)
    return CascadeConfig(guidance=TrajectoryGuidance(trajectory, 1), initial_positions=start, initial_yaw=vehicle.yaw,
                         **_common(scenario))


def lost_times(trace: CascadeTrace, lost_error: float) -> list[Optional[float]]:
    """Per vehicle, the first sample time at which its position error exceeds ``lost_error`` [m]
    or it is tilted past 90 degrees (body z below the horizon: R33 = cos(phi) cos(theta) < 0),
    or the period in which its state became non-finite (the run stopped); None if never."""
    count = trace.position.shape[1]
    out: list[Optional[float]] = [None] * count
    if len(trace.t):
        error = np.linalg.norm(trace.position - trace.reference_position, axis=-1)  # (K, N)
        upside_down = np.cos(trace.euler[..., 0]) * np.cos(trace.euler[..., 1]) < 0
        bad = (error > lost_error) | upside_down
        for i in np.nonzero(bad.any(axis=0))[0]:
            out[i] = float(trace.t[np.argmax(bad[:, i])])
    for i in trace.diverged:
        out[i] = trace.diverged_at if out[i] is None else min(out[i], trace.diverged_at)
    return out


def quad_metrics(trace: CascadeTrace, scenario: QuadScenario) -> dict:
    """metrics.json of a cascade or tracking run (what they share)."""
    count = trace.position.shape[1] if trace.position.ndim == 3 else 0
    lost = lost_times(trace, scenario.simulation.lost_error)
    metrics = {
        "kind": scenario.kind,
        "robots": count,
        "robust": scenario.controller.robust,
        "acceleration": scenario.controller.acceleration,
        "collisions": len(trace.collision_pairs),
        "colliding_pairs": [list(map(int, pair)) for pair in trace.collision_pairs],
        "collision_pairs": [list(map(int, pair)) for pair in trace.collision_pairs],
        "first_contact_s": trace.first_contact_s,
        "min_pair_distance": trace.closest_pair_distance if count > 1 else None,
        "duration": float(trace.t[-1]) if len(trace.t) else 0.0,
        "duration_requested": float(scenario.duration),
        "wall_time_s": trace.wall_time_s,
        "real_time_factor": (float(trace.t[-1]) / trace.wall_time_s) if len(trace.t) and trace.wall_time_s > 0 else None,
        "engine": trace.engine,
        "rotor_saturated_steps": [int(v) for v in trace.rotor_saturated],
        "interrupted": trace.interrupted,
        "reference_fallbacks": trace.reference_fallbacks,
        "controller_fallbacks": trace.controller_fallbacks,
        "field_fallbacks": trace.field_fallbacks,
        "safety_interventions": getattr(trace, "safety_interventions", 0),
        "safety_infeasible": getattr(trace, "safety_infeasible", 0),
        "safety_steps": getattr(trace, "safety_steps", 0),
        "diverged_at_s": trace.diverged_at,
        "lost": lost,
        "lost_vehicles": sum(1 for t in lost if t is not None),
        "lost_error_m": scenario.simulation.lost_error,
    }
    if trace.W is not None:
        metrics["W_final"] = float(trace.W[-1])
        metrics["W_max"] = float(np.max(trace.W))
        # vehicles left out of W(t_f): their alpha is not finite there (lost, or surfaces undefined)
        metrics["W_excluded_final"] = int(np.count_nonzero(~np.all(np.isfinite(trace.alpha[-1] ** 2), axis=-1)))
    return metrics


def tracking_metrics(trace: CascadeTrace, transient: float) -> dict:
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


def _lost_text(m: dict) -> str:
    lost = [(i, t) for i, t in enumerate(m.get("lost", [])) if t is not None]
    if not lost:
        return "no vehicle lost"
    shown = ", ".join(f"{i} at {t:g} s" for i, t in lost[:4]) + (", ..." if len(lost) > 4 else "")
    return f"LOST {len(lost)} (error > {m['lost_error_m']:g} m or tilt > 90 deg: vehicle {shown})"


class _QuadExperiment(Experiment):
    """What the two quadrotor kinds share."""

    report_columns = (
        ("run", lambda n, s, m: n),
        ("kind", lambda n, s, m: m["kind"]),
        ("robots", lambda n, s, m: m["robots"]),
        ("controller", lambda n, s, m: "robust" if m["robust"] else "nominal"),
        ("acceleration", lambda n, s, m: m["acceleration"]),
        ("collisions", lambda n, s, m: m["collisions"]),
        ("min dist [m]", lambda n, s, m: fmt(m["min_pair_distance"], ".3f")),
        ("W(t_f)", lambda n, s, m: fmt(m.get("W_final"), ".3g")),
        ("RMS error [m]", lambda n, s, m: fmt(m.get("rms_position_error_m"), ".4f")),
        ("RMS error after transient [m]", lambda n, s, m: fmt(m.get("rms_position_error_steady_m"), ".4f")),
        ("rotor-saturated steps", lambda n, s, m: sum(m["rotor_saturated_steps"])),
        ("lost", lambda n, s, m: m.get("lost_vehicles", "-")),
        ("loop wall [s]", lambda n, s, m: f"{m['wall_time_s']:.1f}"),
    )

    def estimate(self, scenario) -> Budget:
        """Memory: every controller-rate sample of every vehicle (state, reference, wrench, ...);
        time: the plant steps at the engine's typical cost plus the field updates (docs/limits.md)."""
        rates = scenario.simulation
        vehicles = getattr(getattr(scenario, "robots", None), "count", 1)
        samples = scenario.duration * rates.controller_rate + 1
        memory = 2.5e8 + 1400.0 * samples * vehicles  # measured: quad-8, 3000 s: 3.5 GB peak
        step = 1e-6 if rates.engine == "compiled" else 1e-5
        seconds = scenario.duration * (vehicles * rates.plant_rate * step + rates.field_rate * (5e-4 + 2e-5 * vehicles))
        keys = "duration, robots.count" if vehicles > 1 else "duration, simulation.controller_rate"
        return Budget(memory, seconds, keys, "duration, robots.count, simulation.plant_rate")

    def simulate(self, scenario: QuadScenario, config: CascadeConfig, progress=None, should_stop=None) -> CascadeTrace:
        return simulate_cascade(config, make_engine(scenario.simulation.engine), progress=progress,
                                should_stop=should_stop)

    def measure(self, scenario: QuadScenario, trace: CascadeTrace) -> dict:
        return quad_metrics(trace, scenario)

    def arrays(self, trace: CascadeTrace) -> dict:
        arrays = {"t": trace.t, "position": trace.position, "velocity": trace.velocity, "euler": trace.euler,
                  "reference_position": trace.reference_position, "reference_yaw": trace.reference_yaw,
                  "thrust": trace.thrust, "torque": trace.torque, "min_pair_distance": trace.min_pair_distance}
        if trace.W is not None:
            arrays["W"], arrays["alpha"] = trace.W, trace.alpha
        return arrays

    def _speed(self, m: dict) -> str:
        wall = f"loop wall time {m['wall_time_s']:.1f} s"
        return wall + (f" ({m['real_time_factor']:.2f}x real time)" if m.get("real_time_factor") else "")

    def _controller(self, m: dict) -> str:
        text = ("robust" if m["robust"] else "nominal") + f" backstepping, acceleration {m['acceleration']}"
        if m.get("diverged_at_s") is not None:
            text += f"; a vehicle's state became non-finite at t = {m['diverged_at_s']:g} s and the run stopped"
        return text

    def sweep_row(self, m: dict) -> dict:
        first_lost = min((t for t in m["lost"] if t is not None), default=None)
        return {"collisions": m["collisions"], "min_pair_distance": m["min_pair_distance"],
                "lost_vehicles": m["lost_vehicles"], "first_lost_s": first_lost,
                "rotor_saturated_steps": sum(m["rotor_saturated_steps"]), "wall_time_s": m["wall_time_s"]}

    def _shared_summary(self, rows: list[dict]) -> dict:
        return {"trials_with_collision": sum(1 for r in rows if r["collisions"] > 0),
                "colliding_pairs": sum(r["collisions"] for r in rows),
                "trials_with_lost_vehicle": sum(1 for r in rows if r["lost_vehicles"] > 0),
                "lost_vehicles": sum(r["lost_vehicles"] for r in rows),
                "rotor_saturated_steps_median": median(r["rotor_saturated_steps"] for r in rows)}


class CascadeExperiment(_QuadExperiment):
    """Quadrotors converging to and circulating a time-varying curve (Sec. 5.1.2)."""

    kind = "cascade"
    settings = CascadeScenario
    figures = "plot_cascade_run"
    saved_arrays = ("t", "position", "min_pair_distance", "thrust", "torque", "W")
    sweep_report = (
        CONFIGURATION,
        trials_with("trials_with_collision", "trials with a collision"),
        ("colliding pairs", lambda r: r["colliding_pairs"]),
        trials_with("trials_with_lost_vehicle", "trials with a lost vehicle"),
        ("median W(t_f)", lambda r: number(r["W_final_median"], ".3g")),
        ("median rotor-saturated steps", lambda r: number(r["rotor_saturated_steps_median"], ".0f")),
    )
    sweep_boxes = (BoxPlot("W_final", "W(t_f)", lambda rows, arrays: np.array([r["W_final"] for r in rows])),)

    def build(self, scenario: CascadeScenario) -> CascadeConfig:
        return build_cascade_config(scenario)

    def resolved(self, scenario: CascadeScenario, config: CascadeConfig) -> dict:
        return {"initial_positions": config.initial_positions.tolist(), "sigma": config.curve.sigma}

    def summary(self, m: dict) -> str:
        closest = fmt(m["min_pair_distance"], ".3f") + (" m" if m["min_pair_distance"] is not None else "")
        return (f"{m['robots']} quadrotors, {m['duration']:g} s ({self._controller(m)}): collisions {m['collisions']}, "
                f"min pair distance {closest}, W(t_f) {m['W_final']:.4g}, {_lost_text(m)}, {self._speed(m)}")

    def trial_arrays(self, result) -> dict:
        return {"t": result.t, "W": result.W, "min_pair_distance": result.arrays["min_pair_distance"]}

    def sweep_row(self, m: dict) -> dict:
        return {**super().sweep_row(m), "W_final": m["W_final"], "W_max": m["W_max"]}

    def sweep_summary(self, rows: list[dict], arrays: list[dict]) -> dict:
        return {**self._shared_summary(rows), "W_final_median": median(r["W_final"] for r in rows)}

    def sweep_columns(self) -> tuple[Column, ...]:
        return (Column("collided", lambda r: r["trials_with_collision"]),
                Column("lost", lambda r: r["trials_with_lost_vehicle"]),
                Column("W_final med", lambda r: fmt(r["W_final_median"], ".4g")),
                Column("saturated med", lambda r: fmt(r["rotor_saturated_steps_median"], ".0f")))


class TrackingExperiment(_QuadExperiment):
    """One quadrotor following a time-parameterised reference (Sec. 5.1.1)."""

    kind = "tracking"
    settings = TrackingScenario
    figures = "plot_tracking_run"
    saved_arrays = ("t", "position", "min_pair_distance", "thrust", "torque", "reference_position", "reference_yaw",
                    "euler")
    sweep_report = (
        CONFIGURATION,
        trials_with("trials_with_lost_vehicle", "trials with a lost vehicle"),
        ("median RMS error after the transient [m]", lambda r: number(r["rms_error_steady_median_m"], ".3g")),
        ("the same, trials not lost [m]", lambda r: number(r["rms_error_steady_median_not_lost_m"], ".3g")),
        ("median max error [m]", lambda r: number(r["max_error_median_m"], ".3g")),
        ("median rotor-saturated steps", lambda r: number(r["rotor_saturated_steps_median"], ".0f")),
    )
    # A lost vehicle's error measures nothing but how far it fell: the box shows the others.
    sweep_boxes = (BoxPlot("rms_error_steady", "RMS position error after the transient [m]",
                           lambda rows, arrays: np.array([r["rms_position_error_steady_m"] for r in rows
                                                          if r["lost_vehicles"] == 0], dtype=float),
                           note="trials not lost"),)

    def build(self, scenario: TrackingScenario) -> CascadeConfig:
        return build_tracking_config(scenario)

    def summary(self, m: dict) -> str:
        steady = fmt(m["rms_position_error_steady_m"], ".4f") + (" m" if m["rms_position_error_steady_m"] is not None
                                                                  else "")
        return (f"tracking, {m['duration']:g} s ({self._controller(m)}): RMS position error "
                f"{m['rms_position_error_m']:.4f} m (after {m['steady_from_s']:g} s: {steady}), max "
                f"{m['max_position_error_m']:.3f} m, RMS yaw error {m['rms_yaw_error_rad']:.3f} rad, {_lost_text(m)}, "
                f"{self._speed(m)}")

    def measure(self, scenario: TrackingScenario, trace: CascadeTrace) -> dict:
        return {**quad_metrics(trace, scenario), **tracking_metrics(trace, scenario.simulation.transient)}

    def trial_arrays(self, result) -> dict:
        error = np.linalg.norm(result.position - result.arrays["reference_position"], axis=-1)
        return {"t": result.t, "position_error": error}

    def sweep_row(self, m: dict) -> dict:
        return {**super().sweep_row(m), "rms_position_error_m": m["rms_position_error_m"],
                "rms_position_error_steady_m": m["rms_position_error_steady_m"],
                "max_position_error_m": m["max_position_error_m"]}

    def sweep_summary(self, rows: list[dict], arrays: list[dict]) -> dict:
        ok = [r for r in rows if r["lost_vehicles"] == 0]
        return {**self._shared_summary(rows),
                "rms_error_steady_median_m": median(r["rms_position_error_steady_m"] for r in rows),
                "rms_error_steady_median_not_lost_m": median(r["rms_position_error_steady_m"] for r in ok),
                "max_error_median_m": median(r["max_position_error_m"] for r in rows)}

    def sweep_columns(self) -> tuple[Column, ...]:
        return (Column("lost", lambda r: r["trials_with_lost_vehicle"]),
                Column("RMS steady med", lambda r: fmt(r["rms_error_steady_median_m"], ".4g")),
                Column("(not lost)", lambda r: fmt(r["rms_error_steady_median_not_lost_m"], ".4g")),
                Column("max err med", lambda r: fmt(r["max_error_median_m"], ".3g")),
                Column("saturated med", lambda r: fmt(r["rotor_saturated_steps_median"], ".0f")))


CASCADE = register(CascadeExperiment())
TRACKING = register(TrackingExperiment())
