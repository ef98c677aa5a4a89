"""The ``kind = "dmpc"`` scenario (Ch. 4, Sec. 5.2): its tables, composed from the blocks' own
parameter types (:class:`~curvetrack.mpc.problem.OcpWeights`,
:class:`~curvetrack.mpc.costs.RepulsionConstants`, :class:`~curvetrack.admm.agent.AdmmSettings`,
...), so that each default and rule is written once, beside the code that uses it."""

from __future__ import annotations

import math
from typing import Annotated, Literal, Optional

from pydantic import Field, field_validator, model_validator

from curvetrack.admm.agent import AdmmSettings
from curvetrack.admm.network import Fault, NetworkSettings
from curvetrack.curves.library import NAMED_CURVES
from curvetrack.dmpc.strategy import ControllerLimits, DmpcLoop
from curvetrack.dynamics.planar import PlanarDynamics, PlantIntegration
from curvetrack.fields.planar import LawSettings
from curvetrack.mpc.backends import SolverSettings
from curvetrack.mpc.costs import RepulsionConstants
from curvetrack.mpc.problem import OcpWeights
from curvetrack.params import Length, whole_multiple
from curvetrack.scenario.common import (
    FiniteFloat, Header, Int, NonNegativeFloat, ObstaclesTable, ObstacleTable, PositiveFloat, SafetyTable, Starts, Table,
    Text, check_obstacles, check_safety_margin, expression
)

__all__ = ["CurveSettings", "RobotSettings", "MpcSettings", "NoiseSettings", "SimulationSettings", "DmpcScenario",
           "ScaleSettings", "SCALED", "apply_scale", "TUNED",
           "NetworkTable"]


class CurveSettings(Table):
    """``[curve]``: ``expr`` (alpha(x, y) as text) or ``name`` (a built-in curve)."""

    expr: Optional[Text] = None
    name: Optional[Text] = None

    @field_validator("expr")
    @classmethod
    def _expr_is_safe(cls, value: str | None) -> str | None:
        return value if value is None else expression(value, ("x", "y"))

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


class RobotSettings(PlanarDynamics, Starts):
    """``[robots]``: count, radius r [m], range R [m], the dynamics, and the starts."""

    count: Int(gt=0, le=100000) = 12
    radius: Length = 0.3
    range: PositiveFloat = 1.5
    start_box: Optional[tuple[FiniteFloat, FiniteFloat, FiniteFloat, FiniteFloat]] = (-4.0, 4.0, -4.0, 6.0)
    min_separation: Optional[NonNegativeFloat] = None  # default: 2 radius + 0.2 m
    positions: Optional[list[tuple[FiniteFloat, FiniteFloat]]] = None
    headings: Optional[list[FiniteFloat]] = None  # unicycles [rad] (default: facing the law's velocity at theta_d)

    @field_validator("start_box")
    @classmethod
    def _box_ordered(cls, box):
        if box is not None and not (box[0] < box[1] and box[2] < box[3]):
            raise ValueError("must be [xmin, xmax, ymin, ymax] with xmin < xmax and ymin < ymax")
        return box

    @model_validator(mode="after")
    def _positions_match(self):
        self._check_count()
        if self.headings is not None and (self.dynamics != "unicycle" or len(self.headings) != self.count):
            raise ValueError(f"headings: one per robot ({self.count}) with dynamics = \"unicycle\" only")
        if not self.range > 2 * self.radius:
            raise ValueError(f"range: must exceed 2 radius = {2 * self.radius:g} m (robots would touch before "
                             "they are neighbours)")
        self._check_apart("robots")
        return self


class MpcSettings(DmpcLoop, ControllerLimits, OcpWeights, RepulsionConstants, SolverSettings, AdmmSettings,
                  LawSettings):
    """``[mpc]`` (defaults: Sec. 5.2; readings of ambiguous passages: docs/explanation/readings.md): the loop's
    mode, the controller's limits (``max_neighbours``, ``time_budget``), the OCP's weights, the
    repulsion, the solver, ADMM, the law's convergence function."""

    avoidance: Literal["exponential", "set"] = "exponential"
    eps_e: Optional[PositiveFloat] = None  # default 4 r^2
    # the [[obstacle]] tables in each robot's OCP: a term of its stage cost, or hard constraints
    obstacles: Literal["cost", "constraint"] = "cost"
    # "tuned": the keys of TUNED[robots.dynamics] that the file does not give take the tuned values.
    # Left out of the dumped settings (scenario.json's resolved values, a sweep trial's digest):
    # what it chose is there, key by key
    tuning: Literal["dissertation", "tuned"] = Field("dissertation", exclude=True)


class BaselineSettings(Table):
    """``[baseline]``: with ``mpc.mode = "none"`` every robot applies ``theta`` (default
    ``mpc.theta_d``) at every cycle, with no optimisation: the law alone."""

    theta: Optional[tuple[FiniteFloat, FiniteFloat]] = None


class NoiseSettings(Table):
    """``[noise]``: white Gaussian localisation noise of power ``power_db`` (variance 10^(dB/10) m^2)."""

    power_db: Optional[Annotated[float, Field(strict=True, ge=-300, le=40, allow_inf_nan=False)]] = None

    @property
    def sigma(self) -> float:
        return 0.0 if self.power_db is None else math.sqrt(10 ** (self.power_db / 10))


class SimulationSettings(PlantIntegration):
    """``[simulation]``: how the true plant is integrated between MPC cycles."""


class NetworkTable(NetworkSettings):
    """``[network]``: lost, late and stale messages and presumed-dead neighbours (distributed
    mode; the reading of each key: :mod:`curvetrack.admm.network`, docs/explanation/network.md)."""


class DmpcObstaclesTable(ObstaclesTable):
    """``[obstacles]`` of a DMPC run: the sensing range, ``eta`` the weight of the MPC's obstacle
    cost (default ``mpc.eta3``) and ``margin`` [m] the hard constraint's allowance beyond contact
    (``mpc.obstacles = "constraint"``)."""

    eta: Optional[NonNegativeFloat] = None
    margin: NonNegativeFloat = 0.05


class ScaleSettings(Table):
    """``[scale]``: the robots' length [m] and speed [m/s] units relative to Sec. 5.2's (1, 1).
    Every default of Sec. 5.2 that has a unit is rescaled consistently (time scales as
    length / speed); a key the file gives explicitly keeps its value (see :data:`SCALED`)."""

    length: PositiveFloat = 1.0
    speed: PositiveFloat = 1.0


# What each default scales by, from L (length), S (speed) and T = L / S (time), so that the
# optimal theta of every problem is the unscaled one times S (the costs stay equal): the
# deviation term is horizon * eta * dtheta^2, the repulsion dt * eta3 * (e^(...) or L^4 ...),
# the ADMM term rho / 2 |theta - z|^2 (docs/reference/limits.md has the table).
SCALED = {
    ("duration",): lambda L, S, T, scheme: T,
    ("robots", "radius"): lambda L, S, T, scheme: L,
    ("robots", "range"): lambda L, S, T, scheme: L,
    ("robots", "start_box"): lambda L, S, T, scheme: L,
    ("robots", "kv"): lambda L, S, T, scheme: 1 / T,
    ("mpc", "dt"): lambda L, S, T, scheme: T,
    ("mpc", "horizon"): lambda L, S, T, scheme: T,
    ("mpc", "theta_d"): lambda L, S, T, scheme: S,
    ("mpc", "theta_max"): lambda L, S, T, scheme: S,
    ("mpc", "eta1"): lambda L, S, T, scheme: 1 / (T * S**2),
    ("mpc", "eta2"): lambda L, S, T, scheme: 1 / (T * S**2),
    ("mpc", "eta3"): lambda L, S, T, scheme: 1 / T if scheme == "exponential" else 1 / (T * L**4),
    ("mpc", "rho"): lambda L, S, T, scheme: 1 / S**2,
    ("mpc", "zeta"): lambda L, S, T, scheme: 1 / L**2,
    ("mpc", "eps_s"): lambda L, S, T, scheme: L,
    # unicycles' limits and the safety filter's lengths and rates (its bounds when given)
    ("robots", "max_speed"): lambda L, S, T, scheme: S,
    ("robots", "min_speed"): lambda L, S, T, scheme: S,
    ("robots", "max_turn_rate"): lambda L, S, T, scheme: 1 / T,
    ("robots", "look_ahead"): lambda L, S, T, scheme: L,
    ("safety", "margin"): lambda L, S, T, scheme: L,
    ("safety", "gamma"): lambda L, S, T, scheme: 1 / T,
    ("safety", "time_horizon"): lambda L, S, T, scheme: T,
    ("safety", "max_speed"): lambda L, S, T, scheme: S,
    ("safety", "max_acceleration"): lambda L, S, T, scheme: S / T,
}


def _defaults() -> dict:
    """Sec. 5.2's defaults of the scaled keys (eps_e = 4 r^2 and min_separation = 2 r + 0.2 m
    follow the scaled radius; the 0.2 m is scaled too)."""
    tables = {"robots": RobotSettings, "mpc": MpcSettings, "safety": SafetyTable}
    out = {("duration",): DmpcScenario.model_fields["duration"].default}
    for path in SCALED:
        if len(path) == 2:
            out[path] = tables[path[0]].model_fields[path[1]].default
    return out


# ``mpc.tuning = "tuned"``: the settings `curvetrack tune` chose for dmpc-baseline (12 robots,
# scored across the small and big quartics and the star), per dynamics; the study, its held-out
# evaluation and the comparison with the law + CBF are in docs/explanation/dmpc-speed.md. Every
# other key keeps Sec. 5.2's default, and a key the file gives keeps its value.
TUNED: dict[str, dict[str, object]] = {
    "single": {  # study runs/tune-single: 30 trials x 3 seeds x 3 curves; trial 27
        "avoidance": "set", "eta1": 1.200976777302053, "eta2": 0.9874537197331168, "eta3": 187.69653263788155,
        "eps_s": 0.05308907835713046, "horizon": 1.0, "admm_iterations": 10, "rho": 10.601135930455364,
        "admm_reset": "previous",
    },
    "double": {  # study runs/tune-double: 30 trials x 3 seeds x 3 curves; trial 29
        "avoidance": "set", "eta1": 6.417026363871303, "eta2": 0.3260339805961564, "eta3": 200.9287829369748,
        "eps_s": 0.16504276495392484, "horizon": 1.0, "admm_iterations": 11, "rho": 3.455209974643211,
        "admm_reset": "zero",
    },
}


def _units(scale) -> tuple[float, float] | None:
    """(length, speed) of a ``[scale]`` table (1, 1 without one); None if either is not a valid
    number (the table's own validation then names the key)."""
    scale = scale if isinstance(scale, dict) else {}
    length, speed = scale.get("length", 1.0), scale.get("speed", 1.0)
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v <= 1e9 for v in (length, speed)):
        return None
    return length, speed


def _tuned(data: dict) -> dict:
    """The :data:`TUNED` values for the table's dynamics if it asks for ``mpc.tuning = "tuned"``."""
    mpc, robots = data.get("mpc"), data.get("robots", {})
    if not isinstance(mpc, dict) or mpc.get("tuning") != "tuned" or not isinstance(robots, dict):
        return {}
    return TUNED.get(robots.get("dynamics", RobotSettings.model_fields["dynamics"].default), {})


def apply_scale(data: dict) -> dict:
    """A scenario table with ``[scale]`` and ``mpc.tuning`` applied to every key it does not give:
    the key's default (Sec. 5.2's, or the tuned value with ``mpc.tuning = "tuned"``) in the
    ``[scale]`` units."""
    scaled = isinstance(data.get("scale"), dict) and bool(data["scale"])
    tuned = _tuned(data)
    units = _units(data.get("scale"))
    if not (scaled or tuned) or units is None:
        return data
    length, speed = units
    data = {key: (dict(value) if isinstance(value, dict) else value) for key, value in data.items()}
    mpc = data.setdefault("mpc", {})
    robots = data.setdefault("robots", {})
    safety = data.setdefault("safety", {}) if scaled else data.get("safety", {})
    if not isinstance(mpc, dict) or not isinstance(robots, dict) or not isinstance(safety, dict):
        return data
    for key, value in tuned.items():  # the tuned keys without a unit (the scheme first: eta3's unit follows it)
        if ("mpc", key) not in SCALED and key not in mpc:
            mpc[key] = value
    scheme = mpc.get("avoidance", "exponential")
    time_unit = length / speed
    for path, default in _defaults().items():
        table = data if len(path) == 1 else data.get(path[0])
        if not isinstance(table, dict):
            continue
        if path[0] == "mpc" and path[-1] in tuned:
            default = tuned[path[-1]]
        elif not scaled:
            continue
        if path[-1] in table or default is None:
            continue
        factor = SCALED[path](length, speed, time_unit, scheme)
        table[path[-1]] = [v * factor for v in default] if isinstance(default, tuple) else default * factor
    if scaled and "min_separation" not in robots:
        radius = robots.get("radius", RobotSettings.model_fields["radius"].default)
        if isinstance(radius, (int, float)):
            robots["min_separation"] = 2 * radius + 0.2 * length
    return data


MAX_EXPONENT = 300.0  # e^300 = 2e130: the repulsion and its derivatives stay finite at contact


class DmpcScenario(Header):
    """A ``kind = "dmpc"`` scenario file."""

    kind: Literal["dmpc"] = "dmpc"
    duration: PositiveFloat = 40.0
    curve: CurveSettings
    robots: RobotSettings = RobotSettings()
    mpc: MpcSettings = MpcSettings()
    noise: NoiseSettings = NoiseSettings()
    simulation: SimulationSettings = SimulationSettings()
    scale: ScaleSettings = ScaleSettings()
    network: NetworkTable = NetworkTable()
    fault: list[Fault] = []  # [[fault]] robot, at, kind
    safety: SafetyTable = SafetyTable()
    baseline: BaselineSettings = BaselineSettings()
    obstacle: list[ObstacleTable] = Field([], max_length=64)  # [[obstacle]]
    obstacles: DmpcObstaclesTable = DmpcObstaclesTable()

    @model_validator(mode="before")
    @classmethod
    def _scaled_defaults(cls, data):
        return apply_scale(data) if isinstance(data, dict) else data

    def stopping_room(self) -> Optional[tuple[float, float, float]]:
        """With the sampled "stopping" barrier (double integrators, the filter on): the distance
        a pair keeps at rest, 2 r + margin + eps (docs/explanation/safety.md), the sub-step and the
        acceleration bound; None otherwise."""
        if not (self.safety.filter == "cbf" and self.safety.barrier == "stopping" and self.robots.dynamics == "double"):
            return None
        from curvetrack.safety.barrier import sampling_room
        from curvetrack.safety.filter import command_bound

        a_max = command_bound(self.safety, "acceleration", self.mpc.theta_max, self.robots.kv)
        tau = self.mpc.dt / self.simulation.substeps
        return 2 * self.robots.radius + self.safety.margin + sampling_room(2, a_max, tau), tau, a_max

    def _check_sampled_barrier(self) -> None:
        room = self.stopping_room()
        if room is None:
            return
        kept, tau, a_max = room
        reach = self.safety.reach(self.robots.range)
        if not kept < reach:
            raise ValueError(f"safety.barrier: the stopping barrier keeps {kept:g} m between robots at rest (2 radius + "
                             f"margin and the room a {tau:g} s sub-step at {a_max:g} m/s^2 needs), not less than the "
                             f"{reach:g} m the filter sees: no speed is left to approach a neighbour (raise "
                             "simulation.substeps or lower safety.max_acceleration)")

    @model_validator(mode="after")
    def _duration_whole_cycles(self):
        if self.duration < self.mpc.dt * (1 - 1e-9):
            raise ValueError(f"duration: {self.duration:g} s is shorter than one cycle (mpc.dt = {self.mpc.dt:g} s)")
        if not whole_multiple(self.duration, self.mpc.dt):
            raise ValueError(f"duration: {self.duration} s is not a whole number of dt = {self.mpc.dt} s cycles")
        if self.robots.positions is None and self.robots.start_box is None:
            raise ValueError("robots: give 'positions' or 'start_box'")
        failed: dict[int, int] = {}
        for k, fault in enumerate(self.fault):
            if fault.robot in failed:  # which would win is no rule anyone could guess: one fault per robot
                first = self.fault[failed[fault.robot]]
                raise ValueError(f'fault.robot: items {failed[fault.robot]} and {k} both fail robot {fault.robot} '
                                 f'("{first.kind}" at {first.at:g} s, "{fault.kind}" at {fault.at:g} s): give each robot '
                                 'one fault')
            failed[fault.robot] = k
            if fault.robot >= self.robots.count:
                raise ValueError(f"fault.robot: item {k}: robot {fault.robot} does not exist (robots 0.."
                                 f"{self.robots.count - 1})")
            if fault.at >= self.duration:
                raise ValueError(f"fault.at: item {k}: {fault.at:g} s is not within the run (duration {self.duration:g} s)")
        check_safety_margin(self.safety, self.robots.radius, self.robots.range,
                            self.robots.look_ahead if self.robots.dynamics == "unicycle" else 0.0)
        self._check_sampled_barrier()
        # a path is evaluated at every sub-step (contacts, the filter) and over the last cycle's horizon
        check_obstacles(self.obstacle, 2, self.duration + self.mpc.horizon, self.mpc.dt / self.simulation.substeps,
                        self.robots.radius, self.robots.positions)
        if self.obstacle and self.safety.filter == "orca" and any(t.velocity or t.path for t in self.obstacle):
            raise ValueError('safety.filter: "orca" (RVO2) knows static obstacles only; with a moving obstacle use "cbf"')
        tuned_scheme = TUNED.get(self.robots.dynamics, {}).get("avoidance")
        if self.mpc.tuning == "tuned" and tuned_scheme is not None and self.mpc.avoidance != tuned_scheme:
            raise ValueError(f'mpc.tuning: the tuned settings were chosen for mpc.avoidance = "{tuned_scheme}" (not '
                             f'"{self.mpc.avoidance}"); leave mpc.avoidance out or set it to "{tuned_scheme}"')
        if self.safety.filter == "orca" and self.robots.dynamics != "single":
            raise ValueError(f'safety.filter: "orca" changes velocities (single integrators); with robots.dynamics = '
                             f'"{self.robots.dynamics}" use "cbf"')
        if self.baseline.theta is not None:
            if self.mpc.mode != "none":
                raise ValueError('baseline.theta: applies with mpc.mode = "none" only (the law alone)')
            if max(abs(v) for v in self.baseline.theta) > self.mpc.theta_max:
                raise ValueError(f"baseline.theta: {list(self.baseline.theta)} lies outside the bound mpc.theta_max = "
                                 f"{self.mpc.theta_max:g}")
        if self.mpc.synchrony == "async" and self.mpc.mode != "distributed":
            raise ValueError(f'mpc.synchrony: "async" is asynchronous ADMM, for mpc.mode = "distributed" (not '
                             f'"{self.mpc.mode}")')
        if self.mpc.mode != "distributed" and (self.fault or not self.network.perfect):
            why = "the centralized problem has no messages" if self.mpc.mode == "centralized" else 'mode "none" sends no messages'
            raise ValueError(f'network: lost messages and faults are modelled in mpc.mode = "distributed" only ({why})')
        eps_e = self.eps_e
        if self.mpc.avoidance == "exponential" and self.mpc.exponential_form == "4.23" and self.mpc.zeta * eps_e > MAX_EXPONENT:
            raise ValueError(f"mpc.zeta: zeta * eps_e = {self.mpc.zeta * eps_e:.3g} exceeds {MAX_EXPONENT:g}: the "
                             "repulsion exp(zeta (eps_e - |d|^2)) overflows near contact")
        return self

    @property
    def eps_e(self) -> float:
        """The exponential repulsion's epsilon_e: ``mpc.eps_e``, by default 4 r^2 (the one place
        that default is made)."""
        return self.mpc.eps_e if self.mpc.eps_e is not None else 4 * self.robots.radius**2
