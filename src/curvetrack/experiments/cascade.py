"""The ``"cascade"`` and ``"tracking"`` kinds (Sec. 5.1): settings -> plant, controller, guidance ->
the cascade loop -> metrics (with lost vehicles), figures, sweeps."""

from __future__ import annotations

from typing import Optional

import numpy as np

from curvetrack.controllers.backstepping import IntegralBackstepping
from curvetrack.curves.checks import check_space_curve
from curvetrack.curves.spatial import space_curve_from_expressions
from curvetrack.curves.trajectory import reference_from_expressions
from curvetrack.dynamics.disturbance import ForceDisturbance
from curvetrack.dynamics.quadrotor import Quadrotor
from curvetrack.experiments.budget import Budget
from curvetrack.experiments.kind import BoxPlot, Column, ConfigurationRow, Experiment, Row, configuration_name, fmt, median, register
from curvetrack.experiments.metrics import CascadeMetrics, QuadMetrics, TrackingMetrics, quad_metrics
from curvetrack.fields.cascade import FieldSettings, ModulatedField, ObstacleRule
from curvetrack.obstacles import build_obstacles
from curvetrack.safety import make_filter
from curvetrack.scenario.common import check_obstacles
from curvetrack.scenario.cascade import CascadeScenario, QuadScenario, TrackingScenario
from curvetrack.params import ScenarioError
from curvetrack.starts import perturb, sample_positions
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
           "build_tracking_config"]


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
    obstacles = build_obstacles(scenario.obstacle, scenario.obstacles, 3)
    if robots.positions is not None:
        positions = np.asarray(robots.positions, dtype=float)
    else:  # seeded starts keep half the separation clear of every obstacle
        positions = sample_positions(rng, robots.count, robots.start_box, robots.separation,
                                     clear=obstacles.clear(robots.separation / 2))
    positions = perturb(rng, positions, robots.start_perturbation)
    if len(obstacles) and robots.start_perturbation > 0:  # moved starts: still clear
        try:
            check_obstacles(scenario.obstacle, 3, 0.0, 1.0, robots.radius, positions)
        except ValueError as error:
            raise ScenarioError(f"robots.start_perturbation: {error}") from None
    curve = space_curve_from_expressions(scenario.curve.alpha1, scenario.curve.alpha2, name=scenario.name)
    check_space_curve(curve, positions, robots.start_box)
    field_law = ModulatedField(curve=curve, settings=FieldSettings.pick(robots),
                               obstacles=obstacles if len(obstacles) else None,
                               obstacle_rule=ObstacleRule.pick(scenario.obstacles))
    # the filter of the planar robots, in 3-D on the field's velocities
    bound = scenario.safety.max_speed if scenario.safety.max_speed is not None else robots.v_max
    safety = make_filter(scenario.safety, robots.radius, robots.range, bound, "velocity", dim=3, obstacles=obstacles)
    return CascadeConfig(guidance=FieldGuidance(field_law, len(positions), safety=safety), initial_positions=positions,
                         initial_yaw=robots.yaw, radius=robots.radius, curve=curve, obstacles=obstacles,
                         **_common(scenario))


def build_tracking_config(scenario: TrackingScenario) -> CascadeConfig:
    ref, vehicle = scenario.reference, scenario.vehicle
    start = perturb(np.random.default_rng(scenario.seed), np.asarray([vehicle.position], dtype=float),
                    vehicle.start_perturbation)
    trajectory = reference_from_expressions(ref.x, ref.y, ref.z, ref.yaw, start=start[0], start_yaw=vehicle.yaw,
                                            ramp=ref.ramp)
    return CascadeConfig(guidance=TrajectoryGuidance(trajectory, 1), initial_positions=start, initial_yaw=vehicle.yaw,
                         **_common(scenario))


def _lost_text(m: QuadMetrics) -> str:
    lost = [(i, t) for i, t in enumerate(m.lost) if t is not None]
    if not lost:
        return "no vehicle lost"
    shown = ", ".join(f"{i} at {t:g} s" for i, t in lost[:4]) + (", ..." if len(lost) > 4 else "")
    return f"LOST {len(lost)} (error > {m.lost_error_m:g} m or tilt > 90 deg: vehicle {shown})"


class QuadTrial(Row):
    """What a quadrotor trial's row of results.csv has of both kinds."""

    collisions: int
    min_pair_distance: Optional[float] = None
    lost_vehicles: int = 0
    first_lost_s: Optional[float] = None
    rotor_saturated_steps: int = 0
    wall_time_s: float = 0.0

    @classmethod
    def shared(cls, m: QuadMetrics) -> dict:
        return {"collisions": m.collisions, "min_pair_distance": m.min_pair_distance, "lost_vehicles": m.lost_vehicles,
                "first_lost_s": min((t for t in m.lost if t is not None), default=None),
                "rotor_saturated_steps": sum(m.rotor_saturated_steps), "wall_time_s": m.wall_time_s}


class CascadeTrial(QuadTrial):
    W_final: Optional[float] = None
    W_max: Optional[float] = None

    @classmethod
    def of(cls, m: CascadeMetrics) -> "CascadeTrial":
        return cls(**cls.shared(m), W_final=m.W_final, W_max=m.W_max)


class TrackingTrial(QuadTrial):
    rms_position_error_m: Optional[float] = None
    rms_position_error_steady_m: Optional[float] = None
    max_position_error_m: Optional[float] = None

    @classmethod
    def of(cls, m: TrackingMetrics) -> "TrackingTrial":
        return cls(**cls.shared(m), rms_position_error_m=m.rms_position_error_m,
                   rms_position_error_steady_m=m.rms_position_error_steady_m, max_position_error_m=m.max_position_error_m)


class QuadConfiguration(ConfigurationRow):
    """What a quadrotor configuration's row of collisions.csv has of both kinds."""

    trials_with_lost_vehicle: int = 0
    lost_vehicles: int = 0
    rotor_saturated_steps_median: Optional[float] = None


class CascadeConfiguration(QuadConfiguration):
    W_final_median: Optional[float] = None


class TrackingConfiguration(QuadConfiguration):
    rms_error_steady_median_m: Optional[float] = None
    rms_error_steady_median_not_lost_m: Optional[float] = None
    max_error_median_m: Optional[float] = None


def _trials(key: str, header: str) -> Column:
    """A configuration column "k/n": its trials counted in ``key`` of its trials done."""
    return Column(header, lambda r: f"{getattr(r, key)}/{r.trials_done}")


_QUAD_RUN_COLUMNS = (
    Column("run", lambda name, r: name),
    Column("kind", lambda name, r: r.kind),
    Column("robots", lambda name, r: r.metrics.robots),
    Column("controller", lambda name, r: "robust" if r.metrics.robust else "nominal"),
    Column("acceleration", lambda name, r: r.metrics.acceleration),
    Column("collisions", lambda name, r: r.metrics.collisions),
    Column("min dist [m]", lambda name, r: fmt(r.metrics.min_pair_distance, ".3f")),
)
_QUAD_RUN_END = (
    Column("rotor-saturated steps", lambda name, r: sum(r.metrics.rotor_saturated_steps)),
    Column("lost", lambda name, r: r.metrics.lost_vehicles),
    Column("loop wall [s]", lambda name, r: f"{r.metrics.wall_time_s:.1f}"),
)


class _QuadExperiment(Experiment):
    """What the two quadrotor kinds share."""

    def vehicles(self, scenario) -> int:
        return 1

    def estimate(self, scenario) -> Budget:
        """Memory: every controller-rate sample of every vehicle (state, reference, wrench, ...);
        time: the plant steps at the engine's typical cost plus the field updates (docs/reference/limits.md)."""
        rates = scenario.simulation
        vehicles = self.vehicles(scenario)
        samples = scenario.duration * rates.controller_rate + 1
        memory = 2.5e8 + 1400.0 * samples * vehicles  # measured: quad-8, 3000 s: 3.5 GB peak
        step = 1e-6 if rates.engine == "compiled" else 1e-5
        seconds = scenario.duration * (vehicles * rates.plant_rate * step + rates.field_rate * (5e-4 + 2e-5 * vehicles))
        keys = "duration, robots.count" if vehicles > 1 else "duration, simulation.controller_rate"
        return Budget(memory, seconds, keys, "duration, robots.count, simulation.plant_rate")

    def simulate(self, scenario: QuadScenario, config: CascadeConfig, progress=None, should_stop=None) -> CascadeTrace:
        return simulate_cascade(config, make_engine(scenario.simulation.engine), progress=progress,
                                should_stop=should_stop)

    def measure(self, scenario: QuadScenario, trace: CascadeTrace) -> QuadMetrics:
        return quad_metrics(trace, scenario)

    def arrays(self, trace: CascadeTrace) -> dict:
        arrays = {"t": trace.t, "position": trace.position, "velocity": trace.velocity, "euler": trace.euler,
                  "reference_position": trace.reference_position, "reference_yaw": trace.reference_yaw,
                  "thrust": trace.thrust, "torque": trace.torque, "min_pair_distance": trace.min_pair_distance}
        if trace.W is not None:
            arrays["W"], arrays["alpha"] = trace.W, trace.alpha
        return arrays

    def _speed(self, m: QuadMetrics) -> str:
        wall = f"loop wall time {m.wall_time_s:.1f} s"
        return wall + (f" ({m.real_time_factor:.2f}x real time)" if m.real_time_factor else "")

    def _controller(self, m: QuadMetrics) -> str:
        text = ("robust" if m.robust else "nominal") + f" backstepping, acceleration {m.acceleration}"
        if m.diverged_at_s is not None:
            text += f"; a vehicle's state became non-finite at t = {m.diverged_at_s:g} s and the run stopped"
        return text

    def _shared_summary(self, rows: list[QuadTrial]) -> dict:
        return {"trials_with_collision": sum(1 for r in rows if r.collisions > 0),
                "colliding_pairs": sum(r.collisions for r in rows),
                "trials_with_lost_vehicle": sum(1 for r in rows if r.lost_vehicles > 0),
                "lost_vehicles": sum(r.lost_vehicles for r in rows),
                "rotor_saturated_steps_median": median(r.rotor_saturated_steps for r in rows)}


class CascadeExperiment(_QuadExperiment):
    """Quadrotors converging to and circulating a time-varying curve (Sec. 5.1.2)."""

    kind = "cascade"
    settings = CascadeScenario
    metrics = CascadeMetrics
    trial_row = CascadeTrial
    configuration_row = CascadeConfiguration
    figures = "plot_cascade_run"
    saved_arrays = ("t", "position", "min_pair_distance", "thrust", "torque", "W")
    run_columns = (*_QUAD_RUN_COLUMNS, Column("W(t_f)", lambda name, r: fmt(r.metrics.W_final, ".3g")), *_QUAD_RUN_END)
    configuration_columns = (
        Column("configuration", lambda r: configuration_name(r.configuration)),
        _trials("trials_with_collision", "trials with a collision"),
        Column("colliding pairs", lambda r: r.colliding_pairs),
        _trials("trials_with_lost_vehicle", "trials with a lost vehicle"),
        Column("median W(t_f)", lambda r: fmt(r.W_final_median, ".3g")),
        Column("median rotor-saturated steps", lambda r: fmt(r.rotor_saturated_steps_median, ".0f")),
    )
    sweep_boxes = (BoxPlot("W_final", "W(t_f)", lambda rows, arrays: np.array([r.W_final for r in rows], dtype=float)),)

    def vehicles(self, scenario) -> int:
        return scenario.robots.count

    def build(self, scenario: CascadeScenario) -> CascadeConfig:
        return build_cascade_config(scenario)

    def resolved(self, scenario: CascadeScenario, config: CascadeConfig) -> dict:
        return {"initial_positions": config.initial_positions.tolist(), "sigma": config.curve.sigma}

    def summary(self, m: CascadeMetrics) -> str:
        closest = fmt(m.min_pair_distance, ".3f") + (" m" if m.min_pair_distance is not None else "")
        obstacles = ""
        if m.min_obstacle_distance is not None:
            blocked = "" if m.curve_blocked is None else f", curve blocked {100 * m.curve_blocked:.0f} %"
            obstacles = (f", obstacle contacts {m.obstacle_collisions} (closest {m.min_obstacle_distance:.3f} m centre to "
                         f"surface){blocked}")
        return (f"{m.robots} quadrotors, {m.duration:g} s ({self._controller(m)}): collisions {m.collisions}, "
                f"min pair distance {closest}, W(t_f) {fmt(m.W_final, '.4g')}{obstacles}, {_lost_text(m)}, "
                f"{self._speed(m)}")

    def trial_arrays(self, result) -> dict:
        return {"t": result.t, "W": result.W, "min_pair_distance": result.arrays["min_pair_distance"]}

    def summarise(self, rows: list[CascadeTrial], arrays: list[dict]) -> dict:
        return {**self._shared_summary(rows), "W_final_median": median(r.W_final for r in rows)}


class TrackingExperiment(_QuadExperiment):
    """One quadrotor following a time-parameterised reference (Sec. 5.1.1)."""

    kind = "tracking"
    settings = TrackingScenario
    metrics = TrackingMetrics
    trial_row = TrackingTrial
    configuration_row = TrackingConfiguration
    figures = "plot_tracking_run"
    saved_arrays = ("t", "position", "min_pair_distance", "thrust", "torque", "reference_position", "reference_yaw",
                    "euler")
    run_columns = (*_QUAD_RUN_COLUMNS,
                   Column("RMS error [m]", lambda name, r: fmt(r.metrics.rms_position_error_m, ".4f")),
                   Column("RMS error after transient [m]", lambda name, r: fmt(r.metrics.rms_position_error_steady_m,
                                                                               ".4f")),
                   *_QUAD_RUN_END)
    configuration_columns = (
        Column("configuration", lambda r: configuration_name(r.configuration)),
        _trials("trials_with_lost_vehicle", "trials with a lost vehicle"),
        Column("median RMS error after the transient [m]", lambda r: fmt(r.rms_error_steady_median_m, ".3g")),
        Column("the same, trials not lost [m]", lambda r: fmt(r.rms_error_steady_median_not_lost_m, ".3g")),
        Column("median max error [m]", lambda r: fmt(r.max_error_median_m, ".3g")),
        Column("median rotor-saturated steps", lambda r: fmt(r.rotor_saturated_steps_median, ".0f")),
    )
    # A lost vehicle's error measures nothing but how far it fell: the box shows the others.
    sweep_boxes = (BoxPlot("rms_error_steady", "RMS position error after the transient [m]",
                           lambda rows, arrays: np.array([r.rms_position_error_steady_m for r in rows
                                                          if r.lost_vehicles == 0], dtype=float),
                           note="trials not lost"),)

    def build(self, scenario: TrackingScenario) -> CascadeConfig:
        return build_tracking_config(scenario)

    def summary(self, m: TrackingMetrics) -> str:
        steady = fmt(m.rms_position_error_steady_m, ".4f") + (" m" if m.rms_position_error_steady_m is not None else "")
        return (f"tracking, {m.duration:g} s ({self._controller(m)}): RMS position error "
                f"{fmt(m.rms_position_error_m, '.4f')} m (after {m.steady_from_s:g} s: {steady}), max "
                f"{fmt(m.max_position_error_m, '.3f')} m, RMS yaw error {fmt(m.rms_yaw_error_rad, '.3f')} rad, "
                f"{_lost_text(m)}, {self._speed(m)}")

    def trial_arrays(self, result) -> dict:
        error = np.linalg.norm(result.position - result.arrays["reference_position"], axis=-1)
        return {"t": result.t, "position_error": error}

    def summarise(self, rows: list[TrackingTrial], arrays: list[dict]) -> dict:
        ok = [r for r in rows if r.lost_vehicles == 0]
        return {**self._shared_summary(rows),
                "rms_error_steady_median_m": median(r.rms_position_error_steady_m for r in rows),
                "rms_error_steady_median_not_lost_m": median(r.rms_position_error_steady_m for r in ok),
                "max_error_median_m": median(r.max_position_error_m for r in rows)}


CASCADE = register(CascadeExperiment())
TRACKING = register(TrackingExperiment())
