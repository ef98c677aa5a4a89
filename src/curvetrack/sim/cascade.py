"""The multi-rate cascade (Fig. 3.1): guidance at 10 Hz, backstepping at 100 Hz, plant at 1 kHz.

A :class:`Guidance` turns the measured states into a reference for each vehicle: either the
modulated vector field with the reference (3.14) refreshed at the field rate
(:class:`FieldGuidance`) or a time-parameterised trajectory (:class:`TrajectoryGuidance`).
Each controller period, the controller (its own symbolic period: the law, the non-finite
fallback, its state update) sets the thrust polynomial and the torques, and the plant (its own
symbolic period: thrust polynomial, rotor limits, RK4 at every 1 ms step) integrates (2.1);
:func:`vehicle_period` joins the two into one function of one vehicle, which an engine
(:mod:`curvetrack.sim.engines`, passed in like a solver backend) runs for all vehicles over
each field period. Collisions are checked on every plant step. The only Python loop is over
field periods (time).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Protocol

import casadi as ca
import numpy as np
from pydantic import model_validator

from curvetrack.codegen import CompileError
from curvetrack.controllers.backstepping import (
    MEMORY_SIZE,
    REFERENCE_SIZE,
    IntegralBackstepping,
    ReferenceJet,
)
from curvetrack.curves.spatial import Curve3D, curve_points
from curvetrack.curves.trajectory import TimeReference
from curvetrack.dynamics.disturbance import ForceDisturbance
from curvetrack.dynamics.quadrotor import (
    STATE_SIZE,
    Quadrotor,
    QuadState,
    euler_from_rotation,
    hover_state,
)
from curvetrack.fields.cascade import ModulatedField
from curvetrack.params import Params, PositiveFloat
from curvetrack.obstacles import Obstacles, blocked_share
from curvetrack.safety.filter import FilterCounts
from curvetrack.sim.contacts import ContactLog, ObstacleLog
from curvetrack.sim.engines import CascadeEngine, CompiledEngine, MappedEngine
from curvetrack.sim.trace import Trace

__all__ = ["Guidance", "FieldGuidance", "TrajectoryGuidance", "LoopRates", "CascadeConfig", "CascadeTrace",
           "vehicle_period", "simulate_cascade"]


class Guidance(Protocol):
    """What produces each vehicle's reference. ``refreshed``: ``update`` runs at the field rate
    with the measured states (False: the reference is a function of time only)."""

    refreshed: bool

    def update(self, t: float, state: QuadState) -> None:
        """Refresh the reference from the measured state at time ``t``."""

    def reference(self, t: float) -> ReferenceJet:
        """The reference jet at time ``t``."""


class FieldGuidance:
    """(3.14): xi_r(t) = xi(t0) + u (t - t0), xi_r' = u, higher derivatives 0, psi_r = 0, with u
    the saturated, modulated field at the positions measured at the last update t0."""

    refreshed = True

    def __init__(self, field_law: ModulatedField, count: int, safety=None):
        self.field = field_law
        self.safety = safety  # a SafetyFilter (3-D, velocities) on the field's command, or None
        self.safety_counts = FilterCounts()
        self._origin = np.zeros((count, 3))
        self._velocity = np.zeros((count, 3))
        self._t0 = 0.0
        self.last = None  # the last FieldCommand, for logging
        self.fallbacks = 0  # vehicle-updates whose command was not finite (it hovered instead)
        self._zeros3, self._zeros = np.zeros((count, 3)), np.zeros(count)

    def prepare(self) -> None:
        """What the guidance builds and loads before the loop (the compiled field, the neighbour
        search)."""
        self.field.prepare(len(self._origin))

    def update(self, t: float, state: QuadState) -> None:
        command = self.field.command(state.position, t)
        velocity = command.velocity
        finite = np.all(np.isfinite(velocity), axis=1)
        # A non-finite command never reaches a vehicle: it hovers where it is for this cycle, counted.
        self._velocity = np.where(finite[:, None], velocity, 0.0)
        self.fallbacks += int(np.count_nonzero(~finite))
        if self.safety is not None:  # on the measured positions, at each refresh
            result = self.safety(state.position, self._velocity, t=t)
            self._velocity = result.command
            self.safety_counts.add(result)
        self._origin = state.position.copy()
        self._t0 = t
        self.last = command

    def reference(self, t: float) -> ReferenceJet:
        z3, z = self._zeros3, self._zeros
        return ReferenceJet(self._origin + self._velocity * (t - self._t0), self._velocity, z3, z3, z3, z, z, z)

    def reference_rows(self, times: np.ndarray) -> np.ndarray:
        """:meth:`reference` at many times as rows (K, N, 18)."""
        rows = np.zeros((len(times), len(self._origin), REFERENCE_SIZE))
        rows[:, :, 0:3] = self._origin + self._velocity * (np.asarray(times)[:, None, None] - self._t0)
        rows[:, :, 3:6] = self._velocity
        return rows


class TrajectoryGuidance:
    """The same time-parameterised reference for every vehicle (Sec. 5.1.1)."""

    refreshed = False

    def __init__(self, trajectory: TimeReference, count: int = 1):
        self.trajectory = trajectory
        self.count = count

    def update(self, t: float, state: QuadState) -> None:  # the reference does not depend on the state
        return None

    def reference(self, t: float) -> ReferenceJet:
        return ReferenceJet.from_rows(self.reference_rows(np.array([t]))[0])

    def reference_rows(self, times: np.ndarray) -> np.ndarray:
        """:meth:`reference` at many times as rows (K, N, 18), in one call."""
        values = self.trajectory.evaluate_many(times)  # (K, 18)
        return np.ascontiguousarray(np.broadcast_to(values[:, None, :], (len(times), self.count, REFERENCE_SIZE)))


def _reference_rows(guidance: Guidance, times: np.ndarray) -> np.ndarray:
    many = getattr(guidance, "reference_rows", None)
    if many is not None:
        return np.array(many(times), dtype=float)
    return np.stack([guidance.reference(t).rows() for t in times])


class LoopRates(Params):
    """The three loops of Fig. 3.1 [Hz] (Sec. 5.1.2): the plant (RK4), the controller, the field
    (the guidance's refresh); each a whole multiple of the next."""

    plant_rate: PositiveFloat = 1000.0
    controller_rate: PositiveFloat = 100.0
    field_rate: PositiveFloat = 10.0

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

    @property
    def plant_steps(self) -> int:
        """Plant steps per controller period."""
        return int(round(self.plant_rate / self.controller_rate))

    @property
    def field_periods(self) -> int:
        """Controller periods per field period."""
        return int(round(self.controller_rate / self.field_rate))


@dataclass
class CascadeConfig:
    """One cascade run: the true vehicle, its controller, the guidance, the starts."""

    plant: Quadrotor
    controller: IntegralBackstepping
    guidance: Guidance
    initial_positions: np.ndarray  # (N, 3) [m]
    duration: float  # s, a whole number of controller periods
    initial_yaw: np.ndarray | float = 0.0
    disturbance: ForceDisturbance = field(default_factory=ForceDisturbance)
    rates: LoopRates = LoopRates()
    radius: float = 0.3  # collision when centres are closer than 2 radius
    curve: Optional[Curve3D] = None  # for W (3.12) and alpha in the trace
    obstacles: Optional[Obstacles] = None  # contacts and clearances logged at every plant step

    @property
    def periods(self) -> int:
        """Controller periods in the run."""
        return int(round(self.duration * self.rates.controller_rate))


@dataclass(kw_only=True)
class CascadeTrace(Trace):
    """Samples at the controller rate (see :class:`~curvetrack.sim.trace.Trace`), plus ``euler``
    (K, N, 3), ``reference_position`` (K, N, 3), ``reference_yaw`` (K, N), ``thrust`` (K, N) and
    ``torque`` (K, N, 3) applied after the rotor limits (at the sample time), ``alpha`` (K, N, 2)
    and ``W`` (K,) when a curve is given; ``rotor_saturated`` (N,) plant steps with a rotor at a
    limit; the fallbacks; ``diverged_at`` [s] the period in which a state became non-finite (the
    run stopped there) and ``diverged`` the vehicles it happened to."""

    euler: np.ndarray
    reference_position: np.ndarray
    reference_yaw: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    alpha: Optional[np.ndarray]
    W: Optional[np.ndarray]
    rotor_saturated: np.ndarray
    reference_fallbacks: int = 0  # controller periods that kept the last finite reference
    controller_fallbacks: int = 0  # vehicle-periods whose control was not finite (zero torque instead)
    field_fallbacks: int = 0  # vehicle-updates whose field command was not finite (hovered instead)
    safety_interventions: int = 0  # vehicle-updates whose field velocity the safety filter changed
    safety_infeasible: int = 0  # vehicle-updates it found infeasible (commanded to hover)
    safety_steps: int = 0  # vehicle-updates filtered (0: no filter)
    diverged_at: Optional[float] = None
    diverged: tuple[int, ...] = ()
    engine: str = ""
    # obstacles (none: empty), as the DMPC trace's: per obstacle the closest centre-to-surface
    # distance over every plant step, the (vehicle, obstacle) pairs in contact, their first times
    obstacle_closest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obstacle_collision_pairs: list = field(default_factory=list)
    obstacle_first_contact_s: dict = field(default_factory=dict)
    curve_blocked: np.ndarray = field(default_factory=lambda: np.zeros(0))  # share of Gamma(t) blocked, once a second


def vehicle_period(controller: IntegralBackstepping, plant: Quadrotor, rates: LoopRates) -> ca.Function:
    """One controller period of one vehicle, from the controller's and the plant's own functions:
    vehicle_period(x (18), memory (6), ref (18), est (6), b (3 (2 steps + 1))) -> [x after the
    period (18), memory after it (6), positions after each plant step (3 steps), steps with a
    rotor at a limit (1), the wrench applied at its first step (4), 1 if the control fell back,
    1 if the state stayed finite]."""
    steps = rates.plant_steps
    control = controller.period_function(1.0 / rates.controller_rate)
    motion = plant.period_function(1.0 / rates.plant_rate, steps)
    x, memory = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("mem", MEMORY_SIZE)
    ref, est, b = ca.SX.sym("ref", REFERENCE_SIZE), ca.SX.sym("est", 6), ca.SX.sym("b", 3 * (2 * steps + 1))
    u, memory_next, fallback = control(x, ref, memory, est)
    x_next, positions, saturated, applied, finite = motion(x, u, b)
    return ca.Function("vehicle_period", [x, memory, ref, est, b],
                       [x_next, memory_next, positions, saturated, applied, fallback, finite])


def _kernel(engine: Optional[CascadeEngine], function: ca.Function, steps: int):
    engine = engine if engine is not None else CompiledEngine()
    try:
        return engine.kernel(function, steps), engine.name
    except CompileError as error:  # no C compiler here: the same function mapped, slower
        warnings.warn(f"{error}; running the cascade mapped (CasADi's virtual machine, no compiler)", RuntimeWarning,
                      stacklevel=3)
        fallback = MappedEngine()
        return fallback.kernel(function, steps), fallback.name


def _hold(state: QuadState) -> np.ndarray:
    """Reference rows (N, 18) that hover where the vehicles are, keeping their yaw."""
    rows = np.zeros((state.count, REFERENCE_SIZE))
    rows[:, 0:3] = state.position
    rows[:, 15] = euler_from_rotation(state.rotation)[:, 2]
    return rows


def simulate_cascade(
    config: CascadeConfig,
    engine: Optional[CascadeEngine] = None,
    progress: Optional[Callable[[int, int], None]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
) -> CascadeTrace:
    """Run the cascade for ``config.duration`` s on ``engine`` (default: compiled, falling back
    to mapped with a warning where there is no C compiler). Ctrl-C (or ``should_stop()``, seen
    every field period) ends it early with the finished samples kept (``interrupted``)."""
    run = _CascadeRun(config, engine)
    periods, chunk = config.periods, config.rates.field_periods
    started = time.perf_counter()
    k = 0
    try:
        while k < periods:
            if should_stop is not None and should_stop():
                run.interrupted = True
                break
            if progress is not None:
                progress(k, periods)
            if not run.field_period(k, min(chunk, periods - k)):
                break  # a vehicle's state became non-finite: the run stops there
            k += chunk
    except KeyboardInterrupt:
        run.interrupted = True
    run.finish()
    wall = time.perf_counter() - started
    if progress is not None:
        progress(periods, periods)
    trace = _trace(config, run.chunks, run.n, run.contacts, run.saturated, wall, run.interrupted,
                   run.reference_fallbacks, run.controller_fallbacks, run.diverged_at, run.diverged, run.engine_name)
    if config.obstacles is not None and len(config.obstacles):
        log = run.obstacle_log
        trace = replace(trace, obstacle_closest=log.closest.copy(), obstacle_collision_pairs=log.pairs,
                        obstacle_first_contact_s=log.first_contact_s, curve_blocked=_blocked(config, trace))
    return trace


class _CascadeRun:
    """The state of one cascade run between field periods (see :func:`simulate_cascade`)."""

    WINDOW = 500  # controller periods whose disturbance forces and estimates are evaluated at once

    def __init__(self, config: CascadeConfig, engine: Optional[CascadeEngine]):
        rates = config.rates
        self.config, self.controller, self.guidance = config, config.controller, config.guidance
        self.steps = rates.plant_steps
        self.dt_plant, self.dt_control = 1.0 / rates.plant_rate, 1.0 / rates.controller_rate
        self.kernel, self.engine_name = _kernel(engine, vehicle_period(self.controller, config.plant, rates), self.steps)
        prepare = getattr(self.guidance, "prepare", None)
        if prepare is not None:  # the guidance's own kernels, built before the loop as the engine's is
            prepare()
        state = hover_state(config.initial_positions, config.initial_yaw)
        self.n = state.count
        self.x, self.memory = state.pack(), self.controller.initial_state(self.n).pack()
        self.contacts = ContactLog(2 * config.radius)
        self.closest_since_sample = self.contacts.instant(state.position, 0.0)
        self.obstacle_log = ObstacleLog(config.obstacles if config.obstacles is not None else Obstacles(dim=3),
                                        config.radius)
        self.obstacle_log.instant(state.position, 0.0)
        self.saturated = np.zeros(self.n, dtype=np.int64)
        self.chunks: list[dict] = []
        self.reference_fallbacks = self.controller_fallbacks = 0
        self.diverged_at, self.diverged, self.interrupted = None, (), False
        self.last_reference = None
        params = self.controller.params
        self.applied = np.concatenate([np.full((self.n, 1), params.mass * params.gravity), np.zeros((self.n, 3))],
                                      axis=1)
        self.offsets = np.arange(2 * self.steps + 1) * (self.dt_plant / 2)
        self._window = None  # (first period, forces, estimates) of the disturbances' window
        self.plant_steps = (np.arange(self.steps) + 1) * self.dt_plant

    def references(self, times: np.ndarray) -> np.ndarray:
        """The reference rows (count, N, 18) at ``times``; a non-finite one never reaches a
        controller: the last good one instead, counted."""
        rows = _reference_rows(self.guidance, times)
        finite = np.all(np.isfinite(rows), axis=(1, 2))
        for i in np.nonzero(~finite)[0]:
            self.reference_fallbacks += 1
            rows[i] = rows[i - 1] if i else (self.last_reference if self.last_reference is not None
                                             else _hold(QuadState.unpack(self.x)))
        self.last_reference = rows[-1].copy()
        return rows

    def estimates(self, times: np.ndarray) -> np.ndarray:
        """The xi'' and xi''' the controller is given (count, 6): measured ones (Remark 3.2)
        include the external force b and its rate (plant mismatch and rotor clipping stay
        unknown to the controller); with the model reading, none."""
        if self.controller.gains.acceleration != "measured":
            return np.zeros((len(times), 6))
        disturbance = self.config.disturbance
        return np.column_stack([disturbance.at(times), disturbance.rate_at(times)]) / self.controller.params.mass

    def disturbances(self, k: int, count: int) -> tuple[np.ndarray, np.ndarray]:
        """The external forces (count, 3 (2 steps + 1)) at the half plant steps of controller
        periods k, k + 1, ... and the estimates (count, 6) (:meth:`estimates`), evaluated for
        ``WINDOW`` periods at a time: every time's value is computed on its own, so they are the
        values of one evaluation per period (tested), at a fraction of the calls."""
        window = self._window
        if window is None or not window[0] <= k <= k + count <= window[0] + len(window[1]):
            span = max(count, min(self.WINDOW, self.config.periods - k))
            times = (k + np.arange(span)) * self.dt_control
            forces = self.config.disturbance.at((times[:, None] + self.offsets[None, :]).ravel()).reshape(span, -1)
            window = self._window = (k, forces, self.estimates(times))
        first = k - window[0]
        return window[1][first:first + count], window[2][first:first + count]

    def field_period(self, k: int, count: int) -> bool:
        """The guidance refreshed at period k, then ``count`` controller periods on the engine;
        False when a state became non-finite."""
        if self.guidance.refreshed:
            self.guidance.update(k * self.dt_control, QuadState.unpack(self.x))
        times = (k + np.arange(count)) * self.dt_control
        rows = self.references(times)
        forces, estimates = self.disturbances(k, count)
        batch = self.kernel.run(self.x, self.memory, rows, estimates, forces)
        done = batch.periods
        self.saturated += batch.saturated
        self.controller_fallbacks += batch.fallbacks
        closest = self.contacts.blocks(batch.positions, times[:done, None] + self.plant_steps[None, :])
        self.obstacle_log.blocks(batch.positions, times[:done, None] + self.plant_steps[None, :])
        self.chunks.append({"t": times[:done], "x": batch.start_states, "reference": rows[:done],
                            "applied": batch.applied,
                            "closest": np.concatenate([[self.closest_since_sample], closest[:-1]])})
        if done:
            self.closest_since_sample, self.applied = closest[-1], batch.applied[-1]
        if batch.diverged:
            self.diverged_at = float(times[done - 1])
            self.diverged = tuple(int(i) for i in np.nonzero(~batch.finite)[0])
            return False
        return True

    def finish(self) -> None:
        """The last sample, at the end of the last period (when the run was not cut short)."""
        if self.interrupted or self.diverged_at is not None:
            return
        end = np.array([self.config.periods * self.dt_control])
        final = _reference_rows(self.guidance, end)[0]
        if not np.all(np.isfinite(final)) and self.last_reference is not None:
            final = self.last_reference
        self.chunks.append({"t": end, "x": self.x[None].copy(), "reference": final[None],
                            "applied": self.applied[None], "closest": np.array([self.closest_since_sample])})


def _trace(config, chunks, n, contacts, saturated, wall, interrupted, reference_fallbacks, controller_fallbacks,
           diverged_at, diverged, engine_name) -> CascadeTrace:
    joined = {key: np.concatenate([c[key] for c in chunks]) for key in ("t", "x", "reference", "applied", "closest")} \
        if chunks else {"t": np.zeros(0), "x": np.zeros((0, n, STATE_SIZE)), "reference": np.zeros((0, n, REFERENCE_SIZE)),
                        "applied": np.zeros((0, n, 4)), "closest": np.zeros(0)}
    xs, refs, app = joined["x"], joined["reference"], joined["applied"]
    position = xs[..., 0:3]
    alpha = W = None
    if config.curve is not None and len(joined["t"]):
        alpha, W = _alpha_and_W(config.curve, position, joined["t"])
    return CascadeTrace(
        t=joined["t"], position=position, velocity=xs[..., 3:6], min_pair_distance=joined["closest"],
        collision_pairs=contacts.pairs, first_contact_s=contacts.first_contact_s, wall_time_s=wall,
        interrupted=interrupted, contact_distance=contacts.contact, euler=euler_from_rotation(xs[..., 6:15].reshape(xs.shape[:2] + (3, 3))),
        reference_position=refs[..., 0:3], reference_yaw=refs[..., 15], thrust=app[..., 0], torque=app[..., 1:4],
        alpha=alpha, W=W, rotor_saturated=saturated.astype(int), reference_fallbacks=reference_fallbacks,
        controller_fallbacks=controller_fallbacks, diverged_at=diverged_at, diverged=diverged, engine=engine_name,
        field_fallbacks=int(getattr(config.guidance, "fallbacks", 0)),
        **_safety_counts(getattr(config.guidance, "safety_counts", None)),
    )


def _blocked(config: CascadeConfig, trace: CascadeTrace) -> np.ndarray:
    """The share of the curve Gamma(t) the obstacles block (a vehicle's centre on it closer than
    its radius to a surface), once a second over the run: the curve inside the region the run
    covers (vehicles and obstacles), 1 m wider."""
    if config.curve is None or not len(trace.t):
        return np.zeros(0)
    finite = trace.position[np.all(np.isfinite(trace.position), axis=2)]
    points = np.concatenate([finite[:, :2], config.obstacles.starts[:, :2]])
    low, high = points.min(axis=0) - 1.0, points.max(axis=0) + 1.0
    times = np.arange(0.0, float(trace.t[-1]) + 1e-9, 1.0)
    bounds = (low[0], high[0], low[1], high[1])
    return np.array([blocked_share(curve_points(config.curve, float(t), bounds, 200), config.obstacles, config.radius,
                                   [t])[0] for t in times])


def _safety_counts(counts: Optional[FilterCounts]) -> dict:
    if counts is None:
        return {}
    return {"safety_interventions": counts.interventions, "safety_infeasible": counts.infeasible,
            "safety_steps": counts.steps}


def _alpha_and_W(curve: Curve3D, position: np.ndarray, t: np.ndarray):
    """alpha (K, N, 2) and W (3.12) (K,) at the samples, in one evaluation."""
    count, n = position.shape[:2]
    try:
        points, times = position.reshape(-1, 3), np.repeat(t, n)
        alphas = getattr(curve, "alphas", None)  # SpaceCurve: the alphas alone, without the gradients
        alpha = (alphas(points, times) if alphas is not None else curve.evaluate(points, times).alpha).reshape(count, n, 2)
    except (TypeError, ValueError):  # a Curve3D that takes one scalar time only
        alpha = np.stack([curve.evaluate(p, tk).alpha for p, tk in zip(position, t)])
    squares = alpha**2
    # A vehicle whose alpha is not finite (lost far away, or where the surfaces are undefined)
    # is left out of W rather than making it NaN; W_excluded counts them per sample.
    return alpha, np.sum(np.where(np.isfinite(squares), squares, 0.0), axis=(1, 2))
