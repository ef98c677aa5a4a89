"""Run cascade and tracking scenarios (Sec. 5.1): settings -> plant, controller, guidance -> :class:`RunResult`."""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from curvetrack.controllers.backstepping import BacksteppingGains, IntegralBackstepping
from curvetrack.curves.spatial import space_curve_from_expressions
from curvetrack.curves.trajectory import reference_from_expressions
from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.quadrotor import Quadrotor, QuadrotorParams
from curvetrack.experiments.dmpc import sample_positions
from curvetrack.experiments.result import RunResult
from curvetrack.fields.cascade import ModulatedField
from curvetrack.fields.modulation import ModulationSettings
from curvetrack.scenario.settings import CascadeScenario, TrackingScenario, QuadScenario
from curvetrack.sim.cascade import CascadeConfig, CascadeTrace, FieldGuidance, TrajectoryGuidance, simulate_cascade

__all__ = ["build_cascade_config", "build_tracking_config", "run_cascade", "run_tracking", "quad_metrics"]


def _vehicle_models(scenario: QuadScenario) -> tuple[Quadrotor, IntegralBackstepping]:
    """The true plant (with the mismatch) and the controller (nominal parameters)."""
    p = scenario.plant
    nominal = QuadrotorParams(
        mass=p.mass, arm=p.arm, thrust_coefficient=p.thrust_coefficient, drag_coefficient=p.drag_coefficient,
        max_rotor_force=p.max_rotor_force, inertia=tuple(p.inertia), thrust_limits=tuple(p.thrust_limits),
        torque_limits=tuple(p.torque_limits),
    )
    c = scenario.controller
    gains = BacksteppingGains(
        k1=tuple(c.k1), k2=tuple(c.k2), k_xi=tuple(c.k_xi), k3=tuple(c.k3), k4=tuple(c.k4), k5=c.k5, k6=c.k6,
        k_psi=c.k_psi, zeta=c.zeta, varsigma=c.varsigma, robust=c.robust,
    )
    plant = Quadrotor(nominal.scaled(p.mass_scale, p.inertia_scale))
    return plant, IntegralBackstepping(gains=gains, params=nominal, anti_windup=c.anti_windup)


def _disturbance(scenario: QuadScenario) -> ForceDisturbance:
    return ForceDisturbance(ForcePulse(**d.model_dump()) for d in scenario.disturbance)


def build_cascade_config(scenario: CascadeScenario) -> CascadeConfig:
    robots = scenario.robots
    if robots.positions is not None:
        positions = np.asarray(robots.positions, dtype=float)
    else:
        positions = sample_positions(np.random.default_rng(scenario.seed), robots.count, robots.start_box,
                                     robots.separation)
    curve = space_curve_from_expressions(scenario.curve.alpha1, scenario.curve.alpha2, name=scenario.name)
    field_law = ModulatedField(
        curve=curve,
        settings=ModulationSettings(robots.augmented_radius, robots.range, robots.epsilon),
        v_max=robots.v_max,
        avoidance=robots.avoidance,
    )
    plant, controller = _vehicle_models(scenario)
    rates = scenario.simulation
    return CascadeConfig(
        plant=plant, controller=controller,
        guidance=FieldGuidance(field_law, len(positions), period=1.0 / rates.field_rate),
        initial_positions=positions, initial_yaw=robots.yaw, duration=scenario.duration,
        disturbance=_disturbance(scenario), plant_rate=rates.plant_rate, controller_rate=rates.controller_rate,
        radius=robots.radius, curve=curve, acceleration=scenario.controller.acceleration,
    )


def build_tracking_config(scenario: TrackingScenario) -> CascadeConfig:
    ref = scenario.reference
    trajectory = reference_from_expressions(ref.x, ref.y, ref.z, ref.yaw)
    plant, controller = _vehicle_models(scenario)
    rates = scenario.simulation
    return CascadeConfig(
        plant=plant, controller=controller, guidance=TrajectoryGuidance(trajectory, 1),
        initial_positions=np.asarray([scenario.vehicle.position], dtype=float), initial_yaw=scenario.vehicle.yaw,
        duration=scenario.duration, disturbance=_disturbance(scenario), plant_rate=rates.plant_rate,
        controller_rate=rates.controller_rate, acceleration=scenario.controller.acceleration,
    )


def quad_metrics(trace: CascadeTrace, scenario: QuadScenario) -> dict:
    """metrics.json of a cascade or tracking run."""
    count = trace.position.shape[1] if trace.position.size else 0
    closest = float(np.min(trace.min_pair_distance)) if count > 1 and len(trace.min_pair_distance) else None
    metrics = {
        "kind": scenario.kind,
        "robots": count,
        "robust": scenario.controller.robust,
        "acceleration": scenario.controller.acceleration,
        "collisions": len(trace.colliding_pairs),
        "colliding_pairs": sorted([list(map(int, pair)) for pair in trace.colliding_pairs]),
        "min_pair_distance": closest,
        "duration": float(trace.t[-1]) if len(trace.t) else 0.0,
        "wall_time_s": trace.wall_time_s,
        "real_time_factor": (float(trace.t[-1]) / trace.wall_time_s) if len(trace.t) and trace.wall_time_s > 0 else None,
        "rotor_saturated_steps": [int(v) for v in trace.rotor_saturated],
        "interrupted": trace.interrupted,
        "reference_fallbacks": trace.reference_fallbacks,
        "controller_fallbacks": trace.controller_fallbacks,
        "diverged_at_s": trace.diverged_at,
    }
    if trace.W is not None:
        metrics["W_final"] = float(trace.W[-1])
        metrics["W_max"] = float(np.max(trace.W))
    error = trace.position - trace.reference_position
    if scenario.kind == "tracking" and len(trace.t):
        norm = np.linalg.norm(error, axis=-1)
        steady = trace.t >= scenario.simulation.transient
        metrics["rms_position_error_m"] = float(np.sqrt(np.mean(norm**2)))
        metrics["max_position_error_m"] = float(np.max(norm))
        metrics["rms_position_error_axis_m"] = [float(v) for v in np.sqrt(np.mean(error**2, axis=(0, 1)))]
        metrics["rms_position_error_steady_m"] = float(np.sqrt(np.mean(norm[steady] ** 2))) if steady.any() else None
        metrics["steady_from_s"] = scenario.simulation.transient
        yaw_error = np.angle(np.exp(1j * (trace.euler[..., 2] - trace.reference_yaw)))
        metrics["rms_yaw_error_rad"] = float(np.sqrt(np.mean(yaw_error**2)))
    return metrics


def _result(trace: CascadeTrace, scenario: QuadScenario, extra: dict) -> RunResult:
    arrays = {
        "t": trace.t, "position": trace.position, "velocity": trace.velocity, "euler": trace.euler,
        "reference_position": trace.reference_position, "reference_yaw": trace.reference_yaw,
        "thrust": trace.thrust, "torque": trace.torque, "min_pair_distance": trace.min_pair_distance,
    }
    if trace.W is not None:
        arrays["W"] = trace.W
        arrays["alpha"] = trace.alpha
    settings = scenario.model_dump(mode="json")
    settings["resolved"] = extra
    return RunResult(scenario=settings, metrics=quad_metrics(trace, scenario), arrays=arrays)


def run_cascade(scenario: CascadeScenario, progress: Optional[Callable[[int, int], None]] = None,
                should_stop: Optional[Callable[[], bool]] = None) -> RunResult:
    config = build_cascade_config(scenario)
    trace = simulate_cascade(config, progress=progress, should_stop=should_stop)
    return _result(trace, scenario, {"initial_positions": config.initial_positions.tolist(),
                                     "sigma": config.curve.sigma})


def run_tracking(scenario: TrackingScenario, progress: Optional[Callable[[int, int], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> RunResult:
    config = build_tracking_config(scenario)
    trace = simulate_cascade(config, progress=progress, should_stop=should_stop)
    return _result(trace, scenario, {"initial_positions": config.initial_positions.tolist()})
