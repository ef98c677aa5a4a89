"""The multi-rate cascade (Fig. 3.1): guidance at 10 Hz, backstepping at 100 Hz, plant at 1 kHz.

A :class:`Guidance` turns the measured states into a reference for each vehicle: either the
modulated vector field with the reference (3.14) refreshed at the high-level rate
(:class:`FieldGuidance`) or a time-parameterised trajectory (:class:`TrajectoryGuidance`).
The controller holds T'' and the torques for one controller period; the plant integrates
(2.1) by RK4 with the thrust polynomial of the dynamic extension and the rotor limits applied
at each 1 ms step. Collisions are checked on every plant step. Everything carries a vehicles
axis; the only Python loops are over time. By default each guidance period's controller and
plant work runs as one compiled call (:mod:`curvetrack.sim.cascade_compiled`); the loop per
controller period below stays as its reference (``CascadeConfig.compiled_loop = False``).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Callable, Optional, Protocol

import numpy as np

from curvetrack.codegen import CompileError
from curvetrack.controllers.backstepping import IntegralBackstepping, ReferenceJet
from curvetrack.curves.spatial import Curve3D
from curvetrack.curves.trajectory import TimeReference
from curvetrack.dynamics.disturbance import ForceDisturbance
from curvetrack.dynamics.quadrotor import Quadrotor, QuadState, apply_rotor_limits, euler_from_rotation, hover_state
from curvetrack.dynamics.quadrotor_fast import CompiledQuadrotor
from curvetrack.fields.cascade import ModulatedField
from curvetrack.sim.contacts import pair_distances, pair_distances_over

__all__ = ["Guidance", "FieldGuidance", "TrajectoryGuidance", "CascadeConfig", "CascadeTrace", "simulate_cascade",
           "pair_distances"]


class Guidance(Protocol):
    """What produces each vehicle's reference. ``period`` [s] is how often ``update`` runs
    (``None``: never, the reference is a function of time only)."""

    period: Optional[float]

    def update(self, t: float, state: QuadState) -> None:
        """Refresh the reference from the measured state at time ``t``."""

    def reference(self, t: float) -> ReferenceJet:
        """The reference jet at time ``t``."""


class FieldGuidance:
    """(3.14): xi_r(t) = xi(t0) + u (t - t0), xi_r' = u, higher derivatives 0, psi_r = 0, with u
    the saturated, modulated field at the positions measured at the last update t0."""

    def __init__(self, field_law: ModulatedField, count: int, period: float = 0.1):
        self.field = field_law
        self.period = period
        self._origin = np.zeros((count, 3))
        self._velocity = np.zeros((count, 3))
        self._t0 = 0.0
        self.last = None  # the last FieldCommand, for logging
        self._zeros3, self._zeros = np.zeros((count, 3)), np.zeros(count)

    def update(self, t: float, state: QuadState) -> None:
        command = self.field.command(state.position, t)
        velocity = command.velocity
        finite = np.all(np.isfinite(velocity), axis=1)
        # A non-finite command never reaches a vehicle: it hovers where it is for this cycle.
        self._velocity = np.where(finite[:, None], velocity, 0.0)
        self._origin = state.position.copy()
        self._t0 = t
        self.last = command

    def reference(self, t: float) -> ReferenceJet:
        z3, z = self._zeros3, self._zeros
        return ReferenceJet(self._origin + self._velocity * (t - self._t0), self._velocity, z3, z3, z3, z, z, z)

    def reference_rows(self, times: np.ndarray) -> np.ndarray:
        """:meth:`reference` at many times as rows (K, N, 18) (see :func:`_reference_rows`)."""
        rows = np.zeros((len(times), len(self._origin), 18))
        rows[:, :, 0:3] = self._origin + self._velocity * (np.asarray(times)[:, None, None] - self._t0)
        rows[:, :, 3:6] = self._velocity
        return rows


class TrajectoryGuidance:
    """The same time-parameterised reference for every vehicle (Sec. 5.1.1)."""

    period = None

    def __init__(self, trajectory: TimeReference, count: int = 1):
        self.trajectory = trajectory
        self.count = count

    def update(self, t: float, state: QuadState) -> None:  # the reference does not depend on the state
        return None

    def reference(self, t: float) -> ReferenceJet:
        position, yaw = self.trajectory.evaluate(t)  # (5, 3), (3,): one row per derivative order
        rows = np.broadcast_to(position[:, None, :], (5, self.count, 3))
        angles = np.broadcast_to(yaw[:, None], (3, self.count))
        return ReferenceJet(*rows, *angles)

    def reference_rows(self, times: np.ndarray) -> np.ndarray:
        """:meth:`reference` at many times as rows (K, N, 18), in one call."""
        values = self.trajectory.evaluate_many(times)  # (K, 18)
        return np.ascontiguousarray(np.broadcast_to(values[:, None, :], (len(times), self.count, 18)))


@dataclass
class CascadeConfig:
    """One cascade run. Rates in Hz; the plant rate must be a multiple of the controller rate,
    and the controller rate of the guidance rate."""

    plant: Quadrotor
    controller: IntegralBackstepping
    guidance: Guidance
    initial_positions: np.ndarray  # (N, 3) [m]
    duration: float
    initial_yaw: np.ndarray | float = 0.0
    disturbance: ForceDisturbance = field(default_factory=ForceDisturbance)
    plant_rate: float = 1000.0
    controller_rate: float = 100.0
    radius: float = 0.3  # collision when centres are closer than 2 radius
    curve: Optional[Curve3D] = None  # for W (3.12) and alpha in the trace
    # Where the controller's xi'' and xi''' come from: "model" (the nominal model and the measured
    # states, b unknown: SPEC.md) or "measured" (an accelerometer, Remark 3.2).
    acceleration: str = "model"
    # Integrate each controller period's plant steps in one compiled call (CompiledQuadrotor);
    # False: the NumPy plant step by step (the reference the tests hold it to).
    compiled_plant: bool = True
    # Run controller + plant + collision checks of a whole guidance period in one compiled call
    # (sim/cascade_compiled.py); needs compiled_plant. False: the Python loop per controller period.
    compiled_loop: bool = True

    def steps(self) -> tuple[int, int, int]:
        """(plant steps per controller period, controller periods per guidance period, controller periods)."""
        per_control = int(round(self.plant_rate / self.controller_rate))
        period = self.guidance.period
        per_guidance = 0 if period is None else int(round(period * self.controller_rate))
        return per_control, per_guidance, int(round(self.duration * self.controller_rate))


@dataclass
class CascadeTrace:
    """Samples at the controller rate: ``t`` (K,), ``position``, ``velocity``, ``euler`` (K, N, 3),
    ``reference_position`` (K, N, 3), ``reference_yaw`` (K, N), ``thrust`` (K, N) and ``torque``
    (K, N, 3) applied after the rotor limits (at the sample time), ``alpha`` (K, N, 2) and ``W``
    (K,) when a curve is given, ``min_pair_distance`` (K,) (over the plant steps since the last
    sample); ``colliding_pairs``; ``rotor_saturated`` (N,) plant steps with a rotor at a limit."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    euler: np.ndarray
    reference_position: np.ndarray
    reference_yaw: np.ndarray
    thrust: np.ndarray
    torque: np.ndarray
    alpha: Optional[np.ndarray]
    W: Optional[np.ndarray]
    min_pair_distance: np.ndarray
    colliding_pairs: set
    rotor_saturated: np.ndarray
    wall_time_s: float
    interrupted: bool = False
    reference_fallbacks: int = 0  # controller periods that kept the last finite reference
    controller_fallbacks: int = 0  # vehicle-periods whose control was not finite (zero torque instead)
    diverged_at: Optional[float] = None  # s: the period in which the state became non-finite (run stopped)


def _alpha_and_W(curve: Curve3D, position: np.ndarray, t: np.ndarray):
    """alpha (K, N, 2) and W (3.12) (K,) at the samples, in one evaluation."""
    count, n = position.shape[:2]
    try:
        alpha = curve.evaluate(position.reshape(-1, 3), np.repeat(t, n)).alpha.reshape(count, n, 2)
    except (TypeError, ValueError):  # a Curve3D that takes one scalar time only
        alpha = np.stack([curve.evaluate(p, tk).alpha for p, tk in zip(position, t)])
    return alpha, np.sum(alpha**2, axis=(1, 2))


def _reference_rows(reference: ReferenceJet) -> np.ndarray:
    """A reference jet as the compiled controller's rows (N, 18)."""
    return np.column_stack([reference.position, reference.velocity, reference.acceleration, reference.jerk,
                            reference.snap, reference.yaw, reference.yaw_rate, reference.yaw_acceleration])


def _simulate_compiled(config: CascadeConfig, progress, should_stop) -> CascadeTrace:
    """The loop of :func:`simulate_cascade` with each guidance period's controller and plant
    work in one compiled call (:class:`~curvetrack.sim.cascade_compiled.CompiledCascade`)."""
    from curvetrack.sim.cascade_compiled import CompiledCascade, pack_state, unpack_state

    per_control, per_guidance, periods = config.steps()
    dt_plant, dt_control = 1.0 / config.plant_rate, 1.0 / config.controller_rate
    plant, controller, guidance = config.plant, config.controller, config.guidance
    state = hover_state(config.initial_positions, config.initial_yaw)
    n = state.count
    contact = 2 * config.radius
    kernel = CompiledCascade(controller, plant.params, dt_plant, per_control, dt_control, contact)
    start_memory = controller.initial_state(n)
    memory = np.ascontiguousarray(np.column_stack([start_memory.x_xi, start_memory.x_psi, start_memory.thrust,
                                                   start_memory.thrust_rate]))
    x = pack_state(state)
    colliding = np.zeros((n, n), dtype=np.uint8)
    saturated = np.zeros(n, dtype=np.int64)
    counters = np.zeros(2, dtype=np.int64)
    chunks: list[dict] = []
    closest_since_sample = pair_distances(state.position, contact)[0]
    reference_fallbacks, diverged_at, interrupted = 0, None, False
    last_reference = None
    applied = (np.full(n, controller.params.mass * controller.params.gravity), np.zeros((n, 3)))
    chunk = per_guidance if per_guidance else 10
    offsets = np.arange(2 * per_control + 1) * (dt_plant / 2)
    started = time.perf_counter()
    k = 0
    try:
        while k < periods:
            if should_stop is not None and should_stop():
                interrupted = True
                break
            t = k * dt_control
            if per_guidance and k % per_guidance == 0:
                guidance.update(t, unpack_state(x))
            if progress is not None:
                progress(k, periods)
            count = min(chunk, periods - k)
            times = (k + np.arange(count)) * dt_control
            many = getattr(guidance, "reference_rows", None)
            rows = many(times) if many is not None else np.stack([_reference_rows(guidance.reference(tk))
                                                                  for tk in times])
            finite = np.all(np.isfinite(rows), axis=(1, 2))
            for i in np.nonzero(~finite)[0]:  # never reaches a controller: the last good one instead
                reference_fallbacks += 1
                rows[i] = rows[i - 1] if i else (last_reference if last_reference is not None
                                                 else _reference_rows(_hold(unpack_state(x))))
            last_reference = rows[-1].copy()
            if config.acceleration == "measured":
                mass = controller.params.mass
                estimates = np.column_stack([config.disturbance.at(times), config.disturbance.rate_at(times)]) / mass
            else:
                estimates = np.zeros((count, 6))
            forces = config.disturbance.at((times[:, None] + offsets[None, :]).ravel()).reshape(count, -1, 3)
            result = kernel.run(x, memory, rows, estimates, forces, colliding, saturated, counters)
            done = result.periods
            closest = np.concatenate([[closest_since_sample], result.closest[:-1]])
            chunks.append({"t": times[:done], "x": result.start_states, "reference": rows[:done],
                           "applied": result.applied, "closest": closest[:done]})
            closest_since_sample = result.closest[-1] if done else closest_since_sample
            if done:
                applied = (result.applied[-1, :, 0], result.applied[-1, :, 1:4])
            if result.diverged:
                diverged_at = float(times[done - 1])
                break
            k += count
    except KeyboardInterrupt:
        interrupted = True
    state = unpack_state(x)
    if not interrupted and diverged_at is None:
        final = _reference_rows(guidance.reference(periods * dt_control))
        if not np.all(np.isfinite(final)) and last_reference is not None:
            final = last_reference
        chunks.append({"t": np.array([periods * dt_control]), "x": x[None].copy(), "reference": final[None],
                       "applied": np.concatenate([applied[0][:, None], applied[1]], axis=1)[None],
                       "closest": np.array([closest_since_sample])})
    wall = time.perf_counter() - started
    if progress is not None:
        progress(periods, periods)
    joined = {key: np.concatenate([c[key] for c in chunks]) if chunks else np.zeros((0,)) for key in
              ("t", "x", "reference", "applied", "closest")}
    if chunks:
        xs, refs, app = joined["x"], joined["reference"], joined["applied"]
        position, velocity = xs[..., 0:3], xs[..., 3:6]
        euler = euler_from_rotation(xs[..., 6:15].reshape(xs.shape[:2] + (3, 3)))
        reference_position, reference_yaw = refs[..., 0:3], refs[..., 15]
        thrust, torque = app[..., 0], app[..., 1:4]
    else:
        position = velocity = euler = reference_position = torque = np.zeros((0, n, 3))
        reference_yaw = thrust = np.zeros((0, n))
    alpha = W = None
    if config.curve is not None and len(joined["t"]):
        alpha, W = _alpha_and_W(config.curve, position, joined["t"])
    rows, cols = np.nonzero(colliding)
    return CascadeTrace(
        t=joined["t"], position=position, velocity=velocity, euler=euler, reference_position=reference_position,
        reference_yaw=reference_yaw, thrust=thrust, torque=torque, alpha=alpha, W=W,
        min_pair_distance=joined["closest"], colliding_pairs=set(zip(rows.tolist(), cols.tolist())),
        rotor_saturated=saturated.astype(int), wall_time_s=wall, interrupted=interrupted,
        reference_fallbacks=reference_fallbacks, controller_fallbacks=int(counters[0]), diverged_at=diverged_at,
    )


def simulate_cascade(
    config: CascadeConfig,
    progress: Optional[Callable[[int, int], None]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
) -> CascadeTrace:
    """Run the cascade for ``config.duration`` s; Ctrl-C (or ``should_stop()``) ends it early with
    the finished samples kept (``interrupted``)."""
    if config.acceleration not in ("model", "measured"):
        raise ValueError(f"acceleration: unknown reading {config.acceleration!r}")
    if (config.compiled_loop and config.compiled_plant and isinstance(config.plant, Quadrotor)
            and config.plant.orthonormalize and isinstance(config.controller, IntegralBackstepping)
            and config.steps()[0] <= 64 and len(config.initial_positions) <= 256):
        try:
            return _simulate_compiled(config, progress, should_stop)
        except CompileError as error:  # no C compiler here: the same loop in Python, slower
            warnings.warn(f"{error}; running the cascade in Python", RuntimeWarning, stacklevel=2)
            config = replace(config, compiled_loop=False, compiled_plant=False)
    per_control, per_guidance, periods = config.steps()
    dt_plant = 1.0 / config.plant_rate
    dt_control = 1.0 / config.controller_rate
    plant, controller, guidance = config.plant, config.controller, config.guidance
    state = hover_state(config.initial_positions, config.initial_yaw)
    n = state.count
    memory = controller.initial_state(n)
    limits = controller.params.thrust_limits
    contact = 2 * config.radius

    samples = {key: [] for key in ("t", "position", "velocity", "euler", "reference_position", "reference_yaw",
                                   "thrust", "torque", "min_pair_distance")}
    colliding: set = set()
    saturated = np.zeros(n, dtype=int)
    closest_since_sample = pair_distances(state.position, contact)[0]
    interrupted = False
    reference_fallbacks = controller_fallbacks = 0
    diverged_at = None
    last_reference = None
    kernel = None
    if config.compiled_plant and isinstance(plant, Quadrotor) and plant.orthonormalize:
        try:
            kernel = CompiledQuadrotor(plant.params, dt_plant, per_control)  # compiled once, then cached
        except CompileError as error:
            warnings.warn(f"{error}; stepping the plant in NumPy", RuntimeWarning, stacklevel=2)
    started = time.perf_counter()
    t = 0.0
    applied = (np.full(n, controller.params.mass * controller.params.gravity), np.zeros((n, 3)))
    if config.acceleration not in ("model", "measured"):
        raise ValueError(f"acceleration: unknown reading {config.acceleration!r}")

    def record(t_now: float, reference: ReferenceJet, thrust, torque, closest):
        samples["t"].append(t_now)
        samples["position"].append(state.position.copy())
        samples["velocity"].append(state.velocity.copy())
        samples["euler"].append(euler_from_rotation(state.rotation))
        samples["reference_position"].append(reference.position.copy())
        samples["reference_yaw"].append(np.asarray(reference.yaw, dtype=float).copy())
        samples["thrust"].append(thrust.copy())
        samples["torque"].append(torque.copy())
        samples["min_pair_distance"].append(closest)

    try:
        for k in range(periods):
            if should_stop is not None and should_stop():
                interrupted = True
                break
            t = k * dt_control
            if per_guidance and k % per_guidance == 0:
                guidance.update(t, state)
            if progress is not None and k % 10 == 0:
                progress(k, periods)
            reference = guidance.reference(t)
            if not all(np.all(np.isfinite(part)) for part in reference):
                # A non-finite reference never reaches a controller: keep the last good one.
                reference_fallbacks += 1
                reference = last_reference if last_reference is not None else _hold(state)
            last_reference = reference
            if config.acceleration == "measured":
                # Remark 3.2: xi'' and xi''' measured/estimated, i.e. including the external force
                # b and its rate; plant mismatch and rotor clipping stay unknown to the controller.
                mass = controller.params.mass
                estimate = (controller.model_acceleration(state, memory) + config.disturbance(t) / mass,
                            controller.model_jerk(state, memory) + config.disturbance.rate(t) / mass)
            else:
                estimate = ()
            output = controller.compute(state, reference, memory, *estimate)
            if not (np.all(np.isfinite(output.torque)) and np.all(np.isfinite(output.thrust_acceleration))):
                # Nor does a non-finite control: those vehicles get zero torque and a held thrust.
                bad = ~(np.all(np.isfinite(output.torque), axis=1) & np.isfinite(output.thrust_acceleration))
                controller_fallbacks += int(bad.sum())
                output = output._replace(
                    torque=np.where(bad[:, None], 0.0, output.torque),
                    thrust_rate=np.where(bad, 0.0, output.thrust_rate),
                    thrust_acceleration=np.where(bad, 0.0, output.thrust_acceleration),
                    z1=np.where(bad[:, None], 0.0, output.z1), z4=np.where(bad, 0.0, output.z4))
            memory_next = controller.advance(memory, output, dt_control)
            if kernel is not None:
                forces = config.disturbance.at(t + np.arange(2 * per_control + 1) * (dt_plant / 2))
                period = kernel.period(state, output.thrust, output.thrust_rate, output.thrust_acceleration,
                                       output.torque, forces)
                saturated += period.saturated.sum(axis=0)
                applied = (period.thrust, period.torque)
                record(t, reference, period.thrust, period.torque, closest_since_sample)
                state = period.state
                closest_since_sample, pairs = pair_distances_over(period.positions, contact)
                colliding.update(map(tuple, pairs.tolist()))
            for j in range(0 if kernel is not None else per_control):
                s = j * dt_plant
                thrust = np.clip(output.thrust + output.thrust_rate * s + 0.5 * output.thrust_acceleration * s * s,
                                 *limits)
                thrust, torque, forces = apply_rotor_limits(thrust, output.torque, plant.params)
                saturated += np.any((forces <= 0.0) | (forces >= plant.params.max_rotor_force), axis=1)
                if j == 0:
                    applied = (thrust, torque)
                    record(t, reference, thrust, torque, closest_since_sample)
                    closest_since_sample = np.inf
                state = plant.step(state, thrust, torque, config.disturbance, t + s, dt_plant)
                closest, pairs = pair_distances(state.position, contact)
                closest_since_sample = min(closest_since_sample, closest)
                colliding.update(map(tuple, pairs.tolist()))
            memory = memory_next
            if not (np.all(np.isfinite(state.position)) and np.all(np.isfinite(state.rotation))):
                # A vehicle was lost (the physics diverged): stop, keeping every finished sample.
                diverged_at = t
                break
    except KeyboardInterrupt:
        interrupted = True
    if not interrupted and diverged_at is None:
        final = guidance.reference(periods * dt_control)
        if not all(np.all(np.isfinite(part)) for part in final) and last_reference is not None:
            final = last_reference
        record(periods * dt_control, final, *applied, closest_since_sample)
    wall = time.perf_counter() - started
    if progress is not None:
        progress(periods, periods)

    arrays = {key: np.asarray(value) for key, value in samples.items()}
    alpha = W = None
    if config.curve is not None and len(arrays["t"]):
        alpha, W = _alpha_and_W(config.curve, arrays["position"], arrays["t"])
    return CascadeTrace(
        t=arrays["t"], position=arrays["position"], velocity=arrays["velocity"], euler=arrays["euler"],
        reference_position=arrays["reference_position"], reference_yaw=arrays["reference_yaw"],
        thrust=arrays["thrust"], torque=arrays["torque"], alpha=alpha, W=W,
        min_pair_distance=arrays["min_pair_distance"], colliding_pairs=colliding, rotor_saturated=saturated,
        wall_time_s=wall, interrupted=interrupted, reference_fallbacks=reference_fallbacks,
        controller_fallbacks=controller_fallbacks, diverged_at=diverged_at,
    )


def _hold(state: QuadState) -> ReferenceJet:
    """Hover where the vehicles are, keeping their yaw."""
    n = state.count
    z3, z = np.zeros((n, 3)), np.zeros(n)
    return ReferenceJet(state.position.copy(), z3, z3, z3, z3, euler_from_rotation(state.rotation)[:, 2], z, z)
