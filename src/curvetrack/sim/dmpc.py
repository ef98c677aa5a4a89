"""The closed loop of the parameterized (distributed) MPC, Sec. 5.2.

Every MPC cycle (dt): measure positions (with localisation noise), let the controller
(:class:`~curvetrack.dmpc.controller.DmpcController`, the same one a user's loop calls) choose
theta for every robot — centralized (5.8), one NLP for all, or distributed (Algorithm 4.1),
ADMM among neighbours — then integrate the true plant over dt with theta held, checking
collisions on the true positions at every integration sub-step.

State is arrays with a leading robots axis; the only per-robot work is the local NLP solves,
handed to the backend in one call per ADMM iteration (or per group of equal neighbour counts).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from curvetrack.admm.network import FaultSchedule
from curvetrack.curves.planar import zero_set
from curvetrack.dmpc.blocks import DmpcBlocks
from curvetrack.dmpc.controller import DmpcController
from curvetrack.dmpc.strategy import Stopped
from curvetrack.mpc.solution import SolverBackend
from curvetrack.obstacles import blocked_share
from curvetrack.safety.filter import FilterCounts
from curvetrack.sim.contacts import ContactLog, ObstacleLog
from curvetrack.sim.trace import Trace

__all__ = ["DmpcTrace", "DmpcWorld", "simulate_dmpc"]


@dataclass(kw_only=True)
class DmpcTrace(Trace):
    """What one simulation recorded (see :class:`~curvetrack.sim.trace.Trace`), T = cycles + 1
    samples at t = k dt: ``theta`` (T-1, N, 2) applied each cycle, ``W`` (T,) (5.7) on the true
    positions, every local solve (S,) (``solve_robot`` -1: the centralized problem),
    ``fallbacks`` robots x cycles in which theta fell back to the last good value,
    ``field_fallbacks`` robots x cycles held in place because the field was not finite on their way,
    ``neighbour_counts`` (T-1, N)."""

    theta: np.ndarray
    W: np.ndarray
    alpha_final: np.ndarray  # (N,) alpha of each robot at the last sample (W's terms are its squares)
    cycle_collision_pairs: list = field(default_factory=list)  # pairs in contact at some sample t = k dt
    solve_cycle: np.ndarray
    solve_robot: np.ndarray
    solve_iteration: np.ndarray
    solve_time_s: np.ndarray
    solve_success: np.ndarray
    solve_status: list[str]
    solve_batched: bool
    fallbacks: int
    neighbour_counts: np.ndarray
    field_fallbacks: int = 0
    cycle_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # wall time of each controller cycle
    budget_stops: int = 0  # cycles whose ADMM stopped at the time budget
    neighbours_truncated: int = 0  # robot-cycles that lost a neighbour to max_neighbours
    build_time_s: float = 0.0  # building (or loading) the problems, before the loop
    messages_sent: int = 0  # over the network model (0 without one)
    messages_lost: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))  # (T-1, N) by sender
    presumed_dead: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) s, first presumed dead (nan: never)
    safety_interventions: int = 0  # robot-substeps whose command the safety filter changed (infeasible ones included)
    safety_infeasible: int = 0  # robot-substeps the filter found infeasible: braked at the bound
    safety_steps: int = 0  # robot-substeps filtered (0: no filter)
    safety_time_s: float = 0.0  # wall time in the safety filter over the run
    # obstacles (none: all empty): per sample the closest centre-to-surface distance (T,), per
    # obstacle the closest (O,), the (robot, obstacle) pairs in contact and their first times
    min_obstacle_distance: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obstacle_closest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obstacle_collision_pairs: list = field(default_factory=list)
    obstacle_first_contact_s: dict = field(default_factory=dict)
    curve_blocked: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (T,) share of the curve blocked
    heading: Optional[np.ndarray] = None  # (T, N) unicycles' headings psi [rad]
    curve_distance_final: Optional[np.ndarray] = None  # (N,) |alpha| / |grad alpha| at the last sample [m]
    # unicycles: the commands taken at every sub-step, their extremes (None: not a unicycle)
    speed_min: Optional[float] = None
    speed_max: Optional[float] = None
    turn_rate_max: Optional[float] = None


class _LimitLog:
    """The extremes of a unicycle's commands (v, omega) over every sub-step."""

    def __init__(self):
        self.low, self.high, self.turn = np.inf, -np.inf, 0.0

    def add(self, controls) -> None:
        if controls is None or not len(controls):
            return
        finite = controls[np.all(np.isfinite(controls), axis=1)]
        if len(finite):
            self.low = min(self.low, float(finite[:, 0].min()))
            self.high = max(self.high, float(finite[:, 0].max()))
            self.turn = max(self.turn, float(np.abs(finite[:, 1]).max()))

    def record(self) -> dict:
        if not np.isfinite(self.low):
            return {}
        return {"speed_min": self.low, "speed_max": self.high, "turn_rate_max": self.turn}


class DmpcWorld:
    """The true side of a DMPC run, one cycle at a time: the plant, its integration over each
    cycle with theta held (collisions checked at every sub-step), localisation noise, robots
    stopped by faults, and the record. :func:`simulate_dmpc` drives it with a controller in
    this process; :mod:`curvetrack.swarm` with agents in their own processes."""

    def __init__(self, config: DmpcBlocks):
        self.config = config
        self.rng = np.random.default_rng(config.seed)
        self.plant = config.plant
        n, cycles, d = config.initial_positions.shape[0], config.cycles, config.plant.state_dim
        self.count = n
        self.state = (self.plant.initial_state(config.initial_positions, config.initial_headings)
                      if config.initial_headings is not None else self.plant.initial_state(config.initial_positions))
        self.positions = np.empty((cycles + 1, n, 2))
        self.velocities = np.zeros((cycles + 1, n, 2))
        self.thetas = np.empty((cycles, n, 2))
        self.counts = np.zeros((cycles, n), dtype=int)
        self.min_distance = np.empty(cycles + 1)
        self.contacts = ContactLog(2 * config.radius)
        self.cycle_contacts = ContactLog(2 * config.radius)  # the same check at the cycle samples t = k dt only
        self.obstacle_log = ObstacleLog(config.obstacles, config.radius)
        self.min_obstacle = np.full(cycles + 1, np.inf)
        self.field_fallbacks = 0
        self.faults = FaultSchedule(config.faults, n)
        self.stopped_from = np.full(n, np.inf)  # robots stopped by the caller (a dead process), from this time
        self.completed = 0
        self.positions[0] = self.state[:, :2]
        if d == 4:
            self.velocities[0] = self.state[:, 2:4]
        self.headings = np.empty((cycles + 1, n)) if d == 3 else None  # unicycles: psi at every sample
        if self.headings is not None:
            self.headings[0] = self.state[:, 2]
        self.limits = _LimitLog()
        self.min_distance[0] = self.contacts.instant(self.state[:, :2], 0.0)
        self.cycle_contacts.instant(self.state[:, :2], 0.0)
        self.min_obstacle[0] = self.obstacle_log.instant(self.state[:, :2], 0.0)
        substeps = config.integration.substeps
        self._substep_times = (np.arange(substeps) + 1) * (config.ocp.dt / substeps)
        self.safety = FilterCounts()
        self.safety_time_s = 0.0
        self._error = np.zeros((n, 2))  # this cycle's localisation error
        # who filters the commands (None: this process, every robot at once); the swarm's world sets
        # a call with the same arguments and substep=k that asks each robot's agent for its own
        self.filter_call = None
        self._safety_rng = np.random.default_rng([config.seed, 0x5AFE])  # apart from the cycle's noise

    def measure(self) -> np.ndarray:
        """The states (N, d) the robots measure at the start of this cycle (noise on positions)."""
        measured = self.state.copy()
        if self.config.noise_sigma > 0:
            measured[:, :2] += self.rng.normal(0.0, self.config.noise_sigma, size=(self.count, 2))
        self._error = measured[:, :2] - self.state[:, :2]
        return measured

    def _filtered(self, state: np.ndarray, theta: np.ndarray, stopped: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The cycle with the safety filter between the law and the plant: at each sub-step the
        law's command on the true state, filtered on the measured positions (the true ones plus
        the cycle's localisation error, or a fresh one per sub-step), held over the sub-step and
        integrated exactly. The states (substeps, N, d) and the last commands (N, 2)."""
        config, plant, safety = self.config, self.plant, self.config.safety
        substeps = config.integration.substeps
        h = config.ocp.dt / substeps
        x, steps = state.copy(), []
        command = np.zeros((self.count, 2))
        fresh = safety.settings.measurement == "substep" and config.noise_sigma > 0
        start = self.completed * config.ocp.dt
        for k in range(substeps):
            error = self._safety_rng.normal(0.0, config.noise_sigma, size=(self.count, 2)) if fresh else self._error
            wanted = plant.command(x, theta)
            started = time.perf_counter()
            points, velocities = plant.filter_inputs(x)
            if self.filter_call is None:
                result = safety(points + error, wanted, velocities, step=h, t=start + k * h)
            else:
                result = self.filter_call(points + error, wanted, velocities, step=h, t=start + k * h, substep=k)
            self.safety_time_s += time.perf_counter() - started
            self.safety.add(result)
            command = result.command
            self.limits.add(plant.controls(x, command))
            x = plant.hold(x, command, h)
            x[stopped] = state[stopped]
            steps.append(x)
        return np.stack(steps), command

    def stopped(self) -> np.ndarray:
        """Robots whose body does not move in this cycle: crashed, stuck, or stopped by the caller."""
        t = self.completed * self.config.ocp.dt
        return self.faults.stopped(t) | (self.stopped_from <= t + 1e-9)

    def advance(self, theta: np.ndarray, counts: Optional[np.ndarray] = None) -> None:
        """Integrate one cycle with ``theta`` (N, 2) held; record it (and the neighbour ``counts``)."""
        config, cycle, state = self.config, self.completed, self.state
        dt = config.ocp.dt
        if counts is not None:
            self.counts[cycle] = counts
        self.thetas[cycle] = theta
        stopped = self.stopped()  # crashed or stuck: the body stays where it is
        if config.safety is not None:
            steps, command = self._filtered(state, theta, stopped)
            velocity = self.plant.commanded_velocity(steps[-1], command)
        else:
            steps = self.plant.trajectory(state, theta, dt, config.integration.substeps, config.integration.integrator)
            velocity = self.plant.velocity_of(steps[-1], theta)
            if steps.shape[2] == 3:  # a unicycle's commands at every sub-step (within the limits by construction)
                starts = np.concatenate([state[None], steps[:-1]]).reshape(-1, 3)
                self.limits.add(self.plant.controls(starts, self.plant.command(starts, np.tile(theta, (len(steps), 1)))))
        # Where the field is not finite (alpha undefined there: log(x) at x <= 0, ...), a robot
        # is held where it was for the cycle, counted; no NaN reaches a state or W.
        held = ~(np.all(np.isfinite(steps), axis=(0, 2)) & np.all(np.isfinite(velocity), axis=1)
                 & np.isfinite(config.curve.alpha(steps[-1, :, :2])))
        if held.any():
            steps[:, held] = self.plant.rest(state, held)[held]
            velocity[held] = 0.0
            self.field_fallbacks += int(held.sum())
        if stopped.any():
            steps[:, stopped] = self.plant.rest(state, stopped)[stopped]
            velocity[stopped] = 0.0
        self.state = steps[-1]
        self.min_distance[cycle + 1] = self.contacts.blocks(steps[None, :, :, :2], cycle * dt + self._substep_times[None])[0]
        self.min_obstacle[cycle + 1] = self.obstacle_log.blocks(steps[None, :, :, :2], cycle * dt + self._substep_times[None])[0]
        self.positions[cycle + 1] = self.state[:, :2]
        self.cycle_contacts.instant(self.positions[cycle + 1], (cycle + 1) * dt)
        self.velocities[cycle + 1] = velocity
        if self.headings is not None:
            self.headings[cycle + 1] = self.state[:, 2]
        self.completed = cycle + 1

    def _blocked(self, done: int) -> np.ndarray:
        """The share of the curve blocked by the obstacles at each sample (empty without any): the
        curve inside the region the run covers (robots, start box, obstacles), 1 m wider."""
        obstacles = self.config.obstacles
        if not len(obstacles):
            return np.zeros(0)
        points = np.concatenate([self.positions[: done + 1].reshape(-1, 2), obstacles.starts[:, :2]])
        low, high = points.min(axis=0) - 1.0, points.max(axis=0) + 1.0
        lines = zero_set(self.config.curve, (low[0], high[0], low[1], high[1]))
        return blocked_share(lines, obstacles, self.config.radius, np.arange(done + 1) * self.config.ocp.dt)

    def trace(self, wall_time_s: float, interrupted: bool, **recorded) -> "DmpcTrace":
        """The record of the completed cycles, with what the controllers ``recorded`` (solve log,
        fallbacks, cycle times, network counts: the :class:`DmpcTrace` fields)."""
        done, dt = self.completed, self.config.ocp.dt
        return DmpcTrace(
            t=np.arange(done + 1) * dt,
            position=self.positions[: done + 1],
            velocity=self.velocities[: done + 1],
            min_pair_distance=self.min_distance[: done + 1],
            collision_pairs=self.contacts.pairs,
            first_contact_s=self.contacts.first_contact_s,
            wall_time_s=wall_time_s,
            interrupted=interrupted,
            contact_distance=self.contacts.contact,
            theta=self.thetas[:done],
            W=self.config.curve.W(self.positions[: done + 1]),
            alpha_final=self.config.curve.alpha(self.positions[done]),
            cycle_collision_pairs=self.cycle_contacts.pairs,
            neighbour_counts=self.counts[:done],
            field_fallbacks=self.field_fallbacks,
            safety_interventions=self.safety.interventions,
            safety_infeasible=self.safety.infeasible,
            safety_steps=self.safety.steps,
            safety_time_s=self.safety_time_s,
            min_obstacle_distance=self.min_obstacle[: done + 1],
            obstacle_closest=self.obstacle_log.closest.copy(),
            obstacle_collision_pairs=self.obstacle_log.pairs,
            obstacle_first_contact_s=self.obstacle_log.first_contact_s,
            curve_blocked=self._blocked(done),
            heading=None if self.headings is None else self.headings[: done + 1],
            curve_distance_final=self.config.curve.distance(self.positions[done]),
            **self.limits.record(),
            **recorded,
        )


def simulate_dmpc(
    config: DmpcBlocks,
    backend: Optional[SolverBackend] = None,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    controller: DmpcController | None = None,
) -> DmpcTrace:
    """Simulate the blocks ``config``; ``progress(done, total)`` after each cycle;
    ``should_stop()`` checked after each cycle and each ADMM iteration (a Ctrl-C handler can set
    it: Ipopt swallows SIGINT inside a solve); a cycle stopped part-way is dropped. Each cycle is
    one :meth:`DmpcController.step` on the measured states (``controller``: a fresh one for
    ``config`` if not given, its problems solved by ``backend``, default the blocks' solver)."""
    built = time.perf_counter()
    if controller is None:
        controller = DmpcController.from_blocks(config, backend)
    build_time = time.perf_counter() - built
    world = DmpcWorld(config)
    cycles = config.cycles
    fallbacks_before = controller.fallbacks
    network = controller.network
    lost_before = len(network.lost_per_cycle) if network is not None else 0

    start = time.perf_counter()
    first_cycle = controller.cycle
    interrupted = False
    try:
        for _ in range(cycles):
            measured = world.measure()
            theta = controller.step(measured[:, :3] if measured.shape[1] == 3 else measured[:, :2],
                                    measured[:, 2:4] if measured.shape[1] == 4 else None, should_stop=should_stop)
            world.advance(theta, controller.last_counts)
            if progress is not None:
                progress(world.completed, cycles)
            if should_stop is not None and should_stop():
                interrupted = world.completed < cycles
                break
    except (KeyboardInterrupt, Stopped):  # Ctrl-C: keep what was finished, the caller saves it
        interrupted = True
    wall = time.perf_counter() - start
    completed = world.completed

    # The cycles of this run (a controller passed in may have run before); a cycle under way
    # when interrupted recorded nothing.
    log = controller.log.window(first_cycle, first_cycle + completed)
    return world.trace(
        wall, interrupted, **log.record(),
        fallbacks=controller.fallbacks - fallbacks_before,
        cycle_time_s=np.asarray(controller.cycle_times_s[first_cycle:first_cycle + completed], dtype=float),
        budget_stops=controller.budget_stops,
        neighbours_truncated=controller.truncated,
        build_time_s=build_time,
        **_network_record(network, lost_before, completed, world.count),
    )


def _network_record(network, lost_before: int, completed: int, n_robots: int) -> dict:
    """The network's counts over this run's completed cycles (a stopped cycle's are dropped)."""
    if network is None:
        return {"messages_lost": np.zeros((completed, n_robots), dtype=int), "presumed_dead": np.full(n_robots, np.nan)}
    lost = network.lost_per_cycle[lost_before:lost_before + completed]
    return {"messages_sent": int(sum(network.sent_per_cycle[lost_before:lost_before + completed])),
            "messages_lost": np.array(lost, dtype=int).reshape(completed, n_robots),
            "presumed_dead": network.presumed_dead_at.copy()}
