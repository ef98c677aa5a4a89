"""Typed, validated scenario settings: a TOML file maps onto these models.

Every table forbids unknown keys; every number has its rule (positive radius, range, count;
horizon a whole number of steps; ...). Errors are reported as one line naming the dotted key
and the rule (:class:`ScenarioError`), never as a traceback.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.curves.library import NAMED_CURVES

__all__ = [
    "CurveSettings",
    "RobotSettings",
    "MpcSettings",
    "NoiseSettings",
    "SimulationSettings",
    "DmpcScenario",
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
    solver: Literal["ipopt"] = "ipopt"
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
