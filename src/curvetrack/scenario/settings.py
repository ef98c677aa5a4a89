"""Typed, validated scenario settings: a TOML file maps onto these models.

Every table forbids unknown keys; every number has its rule (positive radius, range, count;
horizon a whole number of steps; ...). Errors are reported as one line naming the dotted key
and the rule (:class:`ScenarioError`), never as a traceback.
"""

from __future__ import annotations

import math
from dataclasses import asdict

import numpy as np
from typing import Annotated, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from curvetrack.controllers.backstepping import GAINS_5_1, GAINS_5_4
from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.curves.library import NAMED_CURVES

__all__ = [
    "CurveSettings",
    "RobotSettings",
    "MpcSettings",
    "NoiseSettings",
    "SimulationSettings",
    "DmpcScenario",
    "CascadeScenario",
    "TrackingScenario",
    "ControllerSettings",
    "PlantSettings",
    "DisturbanceSettings",
    "QuadRobotSettings",
]

# strict=True: a TOML string "12" is refused where a number is expected (ints pass as floats).
PositiveFloat = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(strict=True, ge=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(strict=True, allow_inf_nan=False)]


def _int(**rules):
    return Annotated[int, Field(strict=True, **rules)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)


class CurveSettings(_Strict):
    """``[curve]``: ``expr`` (alpha(x, y) as text) or ``name`` (a built-in curve)."""

    expr: Optional[Annotated[str, Field(strict=True)]] = None
    name: Optional[Annotated[str, Field(strict=True)]] = None

    @field_validator("expr")
    @classmethod
    def _expr_is_safe(cls, value: str | None) -> str | None:
        if value is not None:
            try:
                parse(value, variables=("x", "y"))
            except ExpressionError as error:
                raise ValueError(str(error)) from None
        return value

    @field_validator("name")
    @classmethod
    def _known_name(cls, value: str | None) -> str | None:
        if value is not None and value not in NAMED_CURVES:
            raise ValueError(f"unknown curve {value!r} (known: {', '.join(NAMED_CURVES)})")
        return value

    @model_validator(mode="after")
    def _one_of(self):
        if (self.expr is None) == (self.name is None):
            raise ValueError("give exactly one of 'expr' or 'name'")
        return self

    @property
    def text(self) -> str:
        return self.expr if self.expr is not None else NAMED_CURVES[self.name]


class RobotSettings(_Strict):
    """``[robots]``."""

    count: _int(gt=0, le=100000) = 12
    radius: PositiveFloat = 0.3
    range: PositiveFloat = 1.5
    dynamics: Literal["single", "double"] = "single"
    kv: PositiveFloat = 2.0
    start_box: Optional[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]] = (-4.0, 4.0, -4.0, 6.0)
    min_separation: Optional[NonNegativeFloat] = None  # default: 2 radius + 0.2 m
    positions: Optional[list[tuple[FiniteFloat, FiniteFloat]]] = None

    @field_validator("start_box")
    @classmethod
    def _box_ordered(cls, box):
        if box is not None and not (box[0] < box[1] and box[2] < box[3]):
            raise ValueError("must be [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax")
        return box

    @model_validator(mode="after")
    def _positions_match(self):
        if self.positions is not None and len(self.positions) != self.count:
            raise ValueError(f"positions: {len(self.positions)} given for count = {self.count}")
        return self

    @property
    def separation(self) -> float:
        return self.min_separation if self.min_separation is not None else 2 * self.radius + 0.2


class MpcSettings(_Strict):
    """``[mpc]`` (defaults: Sec. 5.2; readings of ambiguous passages: SPEC.md)."""

    mode: Literal["distributed", "centralized"] = "distributed"
    dt: PositiveFloat = 0.1
    horizon: PositiveFloat = 1.0
    avoidance: Literal["exponential", "set"] = "exponential"
    solver: Literal["ipopt", "fast"] = "ipopt"  # "fast": projected Newton in compiled C (mpc/fast.py)
    rho: PositiveFloat = 4.0
    admm_iterations: _int(gt=0, le=1000) = 5
    eta1: NonNegativeFloat = 1.0
    eta2: NonNegativeFloat = 2.0
    eta3: NonNegativeFloat = 50.0
    zeta: PositiveFloat = 10.0
    eps_e: Optional[PositiveFloat] = None  # default 4 r^2
    eps_s: NonNegativeFloat = 0.2
    theta_d: tuple[FiniteFloat, FiniteFloat] = (0.5, 0.5)
    theta_max: PositiveFloat = 1.0
    exponential_form: Literal["4.23", "5.9"] = "4.23"
    quadrature: Literal["left", "right"] = "left"
    apply: Literal["theta_ii", "z"] = "theta_ii"
    admm_reset: Literal["zero", "previous"] = "zero"
    convergence: Literal["tanh", "linear"] = "tanh"
    max_iter: _int(gt=0, le=100000) = 200

    @model_validator(mode="after")
    def _whole_steps(self):
        steps = self.horizon / self.dt
        if abs(steps - round(steps)) > 1e-9 * max(1.0, steps):
            raise ValueError(f"horizon: {self.horizon} s is not a whole number of dt = {self.dt} s steps")
        return self

    @property
    def steps(self) -> int:
        return int(round(self.horizon / self.dt))


class NoiseSettings(_Strict):
    """``[noise]``: white Gaussian localisation noise of power ``power_db`` (variance 10^(dB/10) m^2)."""

    power_db: Optional[Annotated[float, Field(strict=True, le=40, allow_inf_nan=False)]] = None

    @property
    def sigma(self) -> float:
        return 0.0 if self.power_db is None else math.sqrt(10 ** (self.power_db / 10))


class SimulationSettings(_Strict):
    """``[simulation]``: how the true plant is integrated between MPC cycles."""

    integrator: Literal["rk4", "euler"] = "rk4"
    substeps: _int(gt=0, le=1000) = 10


class DmpcScenario(_Strict):
    """A ``kind = "dmpc"`` scenario file."""

    kind: Literal["dmpc"] = "dmpc"
    name: Optional[str] = None
    description: Optional[str] = None
    seed: _int(ge=0) = 0
    duration: PositiveFloat = 40.0
    curve: CurveSettings
    robots: RobotSettings = RobotSettings()
    mpc: MpcSettings = MpcSettings()
    noise: NoiseSettings = NoiseSettings()
    simulation: SimulationSettings = SimulationSettings()

    @model_validator(mode="after")
    def _duration_whole_cycles(self):
        cycles = self.duration / self.mpc.dt
        if abs(cycles - round(cycles)) > 1e-9 * max(1.0, cycles):
            raise ValueError(f"duration: {self.duration} s is not a whole number of dt = {self.mpc.dt} s cycles")
        if self.robots.positions is None and self.robots.start_box is None:
            raise ValueError("robots: give 'positions' or 'start_box'")
        return self


# --------------------------------------------------------------------------------------------
# Cascaded quadrotor system (Ch. 3, Sec. 5.1): kind = "cascade" and kind = "tracking".
# --------------------------------------------------------------------------------------------

Gain3 = tuple[PositiveFloat, PositiveFloat, PositiveFloat]


def _expression(text: str, variables: tuple[str, ...]) -> str:
    try:
        parse(text, variables=variables)
    except ExpressionError as error:
        raise ValueError(str(error)) from None
    return text


class SpaceCurveSettings(_Strict):
    """``[curve]`` of a cascade: alpha1(x, y, t) and alpha2 = sigma z - Phi(x, y, t) as text."""

    alpha1: Annotated[str, Field(strict=True)]
    alpha2: Annotated[str, Field(strict=True)]

    @model_validator(mode="after")
    def _valid_surfaces(self):
        from curvetrack.curves.spatial import space_curve_from_expressions

        try:
            space_curve_from_expressions(self.alpha1, self.alpha2)
        except ExpressionError as error:
            raise ValueError(str(error)) from None
        return self


class QuadRobotSettings(_Strict):
    """``[robots]`` of a cascade (Sec. 5.1.2 defaults)."""

    count: _int(gt=0, le=10000) = 4
    radius: PositiveFloat = 0.3
    augmented_radius: PositiveFloat = 0.6
    range: PositiveFloat = 1.4
    epsilon: PositiveFloat = 0.1
    v_max: PositiveFloat = 0.4
    avoidance: bool = True
    positions: Optional[list[tuple[FiniteFloat, FiniteFloat, FiniteFloat]]] = None
    start_box: Optional[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]] = None
    min_separation: Optional[NonNegativeFloat] = None  # default: 2 radius + 0.2 m
    yaw: FiniteFloat = 0.0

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
    def _consistent(self):
        if self.positions is not None and len(self.positions) != self.count:
            raise ValueError(f"positions: {len(self.positions)} given for count = {self.count}")
        if (self.positions is None) == (self.start_box is None):
            raise ValueError("give exactly one of 'positions' or 'start_box'")
        if not self.range > 2 * self.augmented_radius + self.epsilon:
            raise ValueError(f"range: must exceed 2 augmented_radius + epsilon = "
                             f"{2 * self.augmented_radius + self.epsilon:g} m (the denominator of (3.8))")
        if self.augmented_radius <= self.radius:
            raise ValueError("augmented_radius: must exceed radius (Definition 3.3)")
        return self

    @property
    def separation(self) -> float:
        return self.min_separation if self.min_separation is not None else 2 * self.radius + 0.2


class ControllerSettings(_Strict):
    """``[controller]``: the integral backstepping of Sec. 3.3; defaults are gains (5.1).

    ``acceleration``: where the controller's xi'' and xi''' come from -- ``"model"`` (the
    nominal model and the measured states; b unknown: SPEC.md) or ``"measured"`` (Remark 3.2:
    accelerations measured and jerk estimated, so they include the external force b).
    """

    robust: Annotated[bool, Field(strict=True)] = True
    k1: Gain3 = GAINS_5_1.k1
    k2: Gain3 = GAINS_5_1.k2
    k_xi: Gain3 = GAINS_5_1.k_xi
    k3: Gain3 = GAINS_5_1.k3
    k4: Gain3 = GAINS_5_1.k4
    k5: PositiveFloat = GAINS_5_1.k5
    k6: PositiveFloat = GAINS_5_1.k6
    k_psi: PositiveFloat = GAINS_5_1.k_psi
    zeta: PositiveFloat = GAINS_5_1.zeta
    varsigma: PositiveFloat = GAINS_5_1.varsigma
    acceleration: Literal["model", "measured"] = "model"
    anti_windup: Annotated[bool, Field(strict=True)] = True


CASCADE_GAINS = {key: value for key, value in asdict(GAINS_5_4).items() if key != "robust"}  # (5.4)


class PlantSettings(_Strict):
    """``[plant]``: the true vehicle (Table 5.1) and its mismatch to the controller's model."""

    mass_scale: PositiveFloat = 1.0
    inertia_scale: PositiveFloat = 1.0
    mass: PositiveFloat = 2.24
    arm: PositiveFloat = 0.332
    thrust_coefficient: PositiveFloat = 9.5e-6
    drag_coefficient: PositiveFloat = 1.7e-7
    max_rotor_force: PositiveFloat = 12.2
    inertia: Gain3 = (0.0363, 0.0363, 0.0615)
    thrust_limits: tuple[PositiveFloat, PositiveFloat] = (0.01, 48.0)
    torque_limits: Gain3 = (4.0, 4.0, 0.425)

    @field_validator("thrust_limits")
    @classmethod
    def _ordered(cls, limits):
        if not limits[0] < limits[1]:
            raise ValueError("must be [minimum, maximum] with minimum < maximum")
        return limits


class DisturbanceSettings(_Strict):
    """One ``[[disturbance]]`` pulse: ``amplitude`` [N] on ``axis`` for start < t <= end [s]."""

    axis: Literal["x", "y", "z"]
    shape: Literal["sin", "constant"]
    amplitude: FiniteFloat
    frequency: NonNegativeFloat = 0.0
    start: NonNegativeFloat = 0.0
    end: PositiveFloat

    @model_validator(mode="after")
    def _interval(self):
        if not self.end > self.start:
            raise ValueError(f"end: must be after start (got start {self.start:g}, end {self.end:g})")
        return self


class RatesSettings(_Strict):
    """``[simulation]`` of the cascade: loop rates [Hz] (Sec. 5.1.2) and the metric window."""

    plant_rate: PositiveFloat = 1000.0
    controller_rate: PositiveFloat = 100.0
    field_rate: PositiveFloat = 10.0
    transient: NonNegativeFloat = 10.0  # s left out of rms_position_error_steady_m

    @model_validator(mode="after")
    def _multiples(self):
        for fast, slow, name in ((self.plant_rate, self.controller_rate, "plant_rate"),
                                 (self.controller_rate, self.field_rate, "controller_rate")):
            ratio = fast / slow
            if ratio < 1 or abs(ratio - round(ratio)) > 1e-9 * ratio:
                raise ValueError(f"{name}: {fast:g} Hz is not a whole multiple of {slow:g} Hz")
        if self.plant_rate > 100000:
            raise ValueError(f"plant_rate: at most 100000 Hz (got {self.plant_rate:g})")
        return self


class QuadScenario(_Strict):
    """What cascade and tracking scenarios share: controller, plant, disturbances, loop rates."""

    name: Optional[str] = None
    description: Optional[str] = None
    seed: _int(ge=0) = 0
    duration: Annotated[float, Field(strict=True, gt=0, le=36000, allow_inf_nan=False)]
    controller: ControllerSettings = ControllerSettings()
    plant: PlantSettings = PlantSettings()
    disturbance: list[DisturbanceSettings] = []
    simulation: RatesSettings = RatesSettings()

    @model_validator(mode="after")
    def _whole_periods(self):
        periods = self.duration * self.simulation.controller_rate
        if abs(periods - round(periods)) > 1e-9 * max(1.0, periods):
            raise ValueError(f"duration: {self.duration:g} s is not a whole number of controller periods")
        return self


class CascadeScenario(QuadScenario):
    """A ``kind = "cascade"`` scenario: quadrotors circulating a time-varying curve (Sec. 5.1.2)."""

    kind: Literal["cascade"] = "cascade"
    duration: Annotated[float, Field(strict=True, gt=0, le=36000, allow_inf_nan=False)] = 60.0
    curve: SpaceCurveSettings
    robots: QuadRobotSettings
    controller: ControllerSettings = ControllerSettings(**CASCADE_GAINS)

    @model_validator(mode="before")
    @classmethod
    def _cascade_gains(cls, data):
        """Gains left out of ``[controller]`` are those of (5.4), not (5.1)."""
        if isinstance(data, dict) and isinstance(data.get("controller"), dict):
            data = dict(data)
            data["controller"] = {**CASCADE_GAINS, **data["controller"]}
        return data


class VehicleSettings(_Strict):
    """``[vehicle]`` of a tracking run: start position [m] and yaw [rad] (Sec. 5.1.1)."""

    position: tuple[FiniteFloat, FiniteFloat, FiniteFloat] = (0.5, 0.5, 0.5)
    yaw: FiniteFloat = 0.0


class ReferenceSettings(_Strict):
    """``[reference]``: x, y, z as expressions of t; ``yaw`` "velocity" (atan2(y', x')) or an expression of t."""

    x: Annotated[str, Field(strict=True)]
    y: Annotated[str, Field(strict=True)]
    z: Annotated[str, Field(strict=True)]
    yaw: Annotated[str, Field(strict=True)] = "velocity"

    @field_validator("x", "y", "z")
    @classmethod
    def _safe(cls, text: str) -> str:
        return _expression(text, ("t",))

    @field_validator("yaw")
    @classmethod
    def _yaw(cls, text: str) -> str:
        return text if text == "velocity" else _expression(text, ("t",))


class TrackingScenario(QuadScenario):
    """A ``kind = "tracking"`` scenario: one quadrotor following a time-parameterised reference."""

    kind: Literal["tracking"] = "tracking"
    duration: Annotated[float, Field(strict=True, gt=0, le=36000, allow_inf_nan=False)] = 80.0
    reference: ReferenceSettings
    vehicle: VehicleSettings = VehicleSettings()

    @model_validator(mode="after")
    def _finite_reference(self):
        from curvetrack.curves.trajectory import reference_from_expressions

        reference = reference_from_expressions(self.reference.x, self.reference.y, self.reference.z, self.reference.yaw)
        # Every controller instant (and a finer grid) must give a finite reference and derivatives.
        times = np.union1d(np.arange(0.0, self.duration + 1e-9, 1.0 / self.simulation.controller_rate),
                           np.linspace(0.0, self.duration, 20001))
        bad = reference.first_non_finite(times)
        if bad is not None:
            raise ValueError(f"reference: the reference or its derivatives are not finite at t = {bad:g} s")
        return self
