"""The quadrotor scenarios (Ch. 3, Sec. 5.1): ``kind = "cascade"`` and ``kind = "tracking"``.

The tables are the blocks' own parameter types (:class:`~curvetrack.dynamics.quadrotor.QuadrotorParams`,
:class:`~curvetrack.controllers.backstepping.BacksteppingGains`,
:class:`~curvetrack.fields.cascade.FieldSettings`, :class:`~curvetrack.sim.cascade.LoopRates`,
:class:`~curvetrack.dynamics.disturbance.ForcePulse`) with what only a scenario needs added."""

from __future__ import annotations

from typing import Annotated, Literal, Optional

import numpy as np
from pydantic import Field, field_validator, model_validator

from curvetrack.controllers.backstepping import GAINS_5_4, BacksteppingGains
from curvetrack.curves.expr import ExpressionError
from curvetrack.dynamics.disturbance import ForcePulse
from curvetrack.dynamics.quadrotor import QuadrotorParams
from curvetrack.fields.cascade import FieldSettings, ObstacleRule
from curvetrack.params import Length, whole_multiple
from curvetrack.scenario.common import (
    FiniteFloat, Header, Int, NonNegativeFloat, ObstaclesTable, ObstacleTable, PositiveFloat, SafetyTable, Starts, Table,
    Text, check_obstacles, check_safety_margin, expression
)
from curvetrack.sim.cascade import LoopRates

__all__ = ["SpaceCurveSettings", "QuadRobotSettings", "ControllerSettings", "PlantSettings", "DisturbanceSettings",
           "QuadSimulationSettings", "QuadScenario", "CascadeScenario", "VehicleSettings", "ReferenceSettings",
           "TrackingScenario", "CASCADE_GAINS"]

Duration = Annotated[float, Field(strict=True, gt=0, le=36000, allow_inf_nan=False)]
ControllerSettings = BacksteppingGains  # ``[controller]``: the gains (5.1) and the options
DisturbanceSettings = ForcePulse  # one ``[[disturbance]]`` pulse
CASCADE_GAINS = {key: value for key, value in dict(GAINS_5_4).items()
                 if key not in ("robust", "acceleration", "anti_windup")}  # (5.4)


class SpaceCurveSettings(Table):
    """``[curve]`` of a cascade: alpha1(x, y, t) and alpha2 = sigma z - Phi(x, y, t) as text."""

    alpha1: Text
    alpha2: Text

    @field_validator("alpha1", "alpha2")
    @classmethod
    def _safe(cls, text: str) -> str:
        return expression(text, ("x", "y", "z", "t"))

    @model_validator(mode="after")
    def _valid_surfaces(self):
        from curvetrack.curves.spatial import space_curve_from_expressions

        try:
            space_curve_from_expressions(self.alpha1, self.alpha2)
        except ExpressionError as error:
            raise ValueError(str(error)) from None
        return self


class QuadRobotSettings(FieldSettings, Starts):
    """``[robots]`` of a cascade (Sec. 5.1.2 defaults): the field's constants and the starts.

    ``start_perturbation`` [m]: each start moved by a seeded vector drawn uniformly from the ball
    of that radius (0: none), for studies of how sensitive a run is to where it starts."""

    count: Int(gt=0, le=10000) = 4
    radius: Length = 0.3
    positions: Optional[list[tuple[FiniteFloat, FiniteFloat, FiniteFloat]]] = None
    start_box: Optional[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]] = None
    min_separation: Optional[NonNegativeFloat] = None  # default: 2 radius + 0.2 m
    yaw: FiniteFloat = 0.0
    start_perturbation: NonNegativeFloat = 0.0

    @field_validator("positions", mode="before")
    @classmethod
    def _empty_is_none(cls, value):
        # TOML has no null: `--set robots.positions=[]` lets a file's start_box take over.
        return None if isinstance(value, list) and not value else value

    @field_validator("start_box")
    @classmethod
    def _box_ordered(cls, box):
        if box is not None and not (box[0] < box[1] and box[2] < box[3] and box[4] <= box[5]):
            raise ValueError("must be [xmin, xmax, ymin, ymax, zmin, zmax] with each min < max")
        return box

    @model_validator(mode="after")
    def _consistent(self):  # replaces FieldSettings' check, in the order the messages were given
        self._check_count()
        if (self.positions is None) == (self.start_box is None):
            raise ValueError("give exactly one of 'positions' or 'start_box'")
        self.check_range()
        if self.augmented_radius <= self.radius:
            raise ValueError("augmented_radius: must exceed radius (Definition 3.3)")
        self._check_apart("vehicles")
        return self


class PlantSettings(QuadrotorParams):
    """``[plant]``: the true vehicle (Table 5.1) and its mismatch to the controller's model."""

    mass_scale: PositiveFloat = 1.0
    inertia_scale: PositiveFloat = 1.0

    @property
    def nominal(self) -> QuadrotorParams:
        """The vehicle the controller assumes (no mismatch)."""
        return QuadrotorParams.pick(self)

    @property
    def true(self) -> QuadrotorParams:
        """The simulated vehicle: the nominal one with mass and inertia scaled."""
        return self.nominal.scaled(self.mass_scale, self.inertia_scale)


class QuadSimulationSettings(LoopRates):
    """``[simulation]`` of the quadrotor scenarios: the loop rates and what is measured.

    ``transient`` [s] left out of ``rms_position_error_steady_m``; ``lost_error`` [m]: a vehicle
    counts as lost from the first sample its position error exceeds this (or it tilts past
    90 degrees); ``engine``: how the inner loops run ("compiled", or "mapped" without a C
    compiler: see sim/engines.py); ``disturbance_scale`` multiplies every pulse's amplitude."""

    transient: NonNegativeFloat = 10.0
    lost_error: PositiveFloat = 10.0
    engine: Literal["compiled", "mapped"] = "compiled"
    disturbance_scale: NonNegativeFloat = 1.0


class QuadScenario(Header):
    """What cascade and tracking scenarios share: controller, plant, disturbances, loop rates."""

    duration: Duration
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = PlantSettings()
    disturbance: list[DisturbanceSettings] = []
    simulation: QuadSimulationSettings = QuadSimulationSettings()

    @model_validator(mode="after")
    def _whole_periods(self):
        if self.duration < (1 - 1e-9) / self.simulation.controller_rate:
            raise ValueError(f"duration: {self.duration:g} s is shorter than one controller period "
                             f"(1 / simulation.controller_rate = {1 / self.simulation.controller_rate:g} s)")
        if not whole_multiple(self.duration, 1.0 / self.simulation.controller_rate):
            raise ValueError(f"duration: {self.duration:g} s is not a whole number of controller periods")
        return self


class CascadeObstaclesTable(ObstaclesTable, ObstacleRule):
    """``[obstacles]`` of a cascade: the sensing range and how the field keeps clear —
    ``cascade = "modulation"`` (obstacles that never yield) or ``"repulsion"`` (the text's
    repulsion fields, of ``gain`` [m/s], default v_max)."""


class CascadeScenario(QuadScenario):
    """A ``kind = "cascade"`` scenario: quadrotors circulating a time-varying curve (Sec. 5.1.2)."""

    kind: Literal["cascade"] = "cascade"
    duration: Duration = 60.0
    curve: SpaceCurveSettings
    robots: QuadRobotSettings
    controller: ControllerSettings = ControllerSettings(**CASCADE_GAINS)
    safety: SafetyTable = SafetyTable()  # the filter on the field's velocities, in 3-D (docs/explanation/safety.md)
    obstacle: list[ObstacleTable] = Field([], max_length=64)  # [[obstacle]]: sphere, cylinder, box
    obstacles: CascadeObstaclesTable = CascadeObstaclesTable()

    @model_validator(mode="after")
    def _safety_margin(self):
        check_safety_margin(self.safety, self.robots.radius, self.robots.range)
        # every plant step is where a path is evaluated (the contacts; the field and the filter at fewer)
        check_obstacles(self.obstacle, 3, self.duration, 1.0 / self.simulation.plant_rate, self.robots.radius,
                        self.robots.positions)
        if self.safety.filter == "orca":
            raise ValueError('safety.filter: "orca" is planar (RVO2); the cascade filters 3-D velocities: use "cbf"')
        if self.safety.active and self.safety.max_acceleration is not None:
            raise ValueError("safety.max_acceleration: the field commands velocities; give safety.max_speed")
        return self

    @model_validator(mode="before")
    @classmethod
    def _cascade_gains(cls, data):
        """Gains left out of ``[controller]`` are those of (5.4), not (5.1)."""
        if isinstance(data, dict) and isinstance(data.get("controller"), dict):
            data = dict(data)
            data["controller"] = {**CASCADE_GAINS, **data["controller"]}
        return data


class VehicleSettings(Table):
    """``[vehicle]`` of a tracking run: start ``position`` [m] and ``yaw`` [rad] (Sec. 5.1.1), and
    ``start_perturbation`` [m] (the start moved by a seeded vector from the ball of that radius)."""

    position: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = (0.5, 0.5, 0.5)
    yaw: FiniteFloat = 0.0
    start_perturbation: NonNegativeFloat = 0.0


class ReferenceSettings(Table):
    """``[reference]``: x, y, z as expressions of t; ``yaw`` "velocity" (atan2(y', x')) or an
    expression of t; ``ramp`` [s]: 0 (the dissertation) starts the reference where the text puts
    it, away from the vehicle; > 0 blends it in from the vehicle's start pose over that time
    (docs/explanation/readings.md, "The figure-eight start")."""

    x: Text
    y: Text
    z: Text
    yaw: Text = "velocity"
    ramp: NonNegativeFloat = 0.0

    @field_validator("x", "y", "z")
    @classmethod
    def _safe(cls, text: str) -> str:
        return expression(text, ("t",))

    @field_validator("yaw")
    @classmethod
    def _yaw(cls, text: str) -> str:
        return text if text == "velocity" else expression(text, ("t",))


class TrackingScenario(QuadScenario):
    """A ``kind = "tracking"`` scenario: one quadrotor following a time-parameterised reference."""

    kind: Literal["tracking"] = "tracking"
    duration: Duration = 80.0
    reference: ReferenceSettings
    vehicle: VehicleSettings = VehicleSettings()

    @model_validator(mode="after")
    def _finite_reference(self):
        from curvetrack.curves.trajectory import reference_from_expressions

        ref = self.reference
        # With a ramp the reference starts at the vehicle; the start moves by at most the perturbation.
        reference = reference_from_expressions(ref.x, ref.y, ref.z, ref.yaw, start=self.vehicle.position,
                                               start_yaw=self.vehicle.yaw, ramp=ref.ramp)
        # Every controller instant (and a finer grid) must give a finite reference and derivatives.
        times = np.union1d(np.arange(0.0, self.duration + 1e-9, 1.0 / self.simulation.controller_rate),
                           np.linspace(0.0, self.duration, 20001))
        bad = reference.first_non_finite(times)
        if bad is not None:
            raise ValueError(f"reference: the reference or its derivatives are not finite at t = {bad:g} s")
        return self
