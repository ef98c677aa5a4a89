"""The closed loop of the parameterized (distributed) MPC, Sec. 5.2.

Every MPC cycle (dt): measure positions (with localisation noise), form neighbour sets,
choose theta for every robot — centralized (5.8), one NLP for all, or distributed (Algorithm
4.1), ADMM among neighbours — then integrate the true plant over dt with theta held, checking
collisions on the true positions at every integration sub-step.

State is arrays with a leading robots axis; the only per-robot work is the local NLP solves,
grouped by neighbour count and handed to the backend in one call per group.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal

import numpy as np

from curvetrack.admm.agent import (
    AdmmSettings,
    applied_theta,
    fuse,
    neighbour_pairs,
    neighbourhood,
    propose,
    start_cycle,
    update_duals,
)
from curvetrack.dynamics.planar import ClosedLoopPlant
from curvetrack.mpc.problem import (
    OcpSettings,
    build_central_problem,
    build_local_problem,
    pair_mask,
)
from curvetrack.mpc.solution import SolverBackend
from curvetrack.params import Int, Params
from curvetrack.sim.contacts import ContactLog
from curvetrack.sim.trace import Trace

__all__ = ["DmpcLoop", "PlantIntegration", "DmpcConfig", "DmpcTrace", "simulate_dmpc"]

Mode = Literal["distributed", "centralized"]


class DmpcLoop(Params):
    """How theta is chosen each cycle: ``"distributed"`` (Algorithm 4.1, ADMM among neighbours)
    or ``"centralized"`` (one NLP (5.8) for all robots)."""

    mode: Mode = "distributed"


class PlantIntegration(Params):
    """How the true plant is integrated over each MPC cycle (theta held): ``integrator`` and the
    number of ``substeps`` (collisions are checked at every one)."""

    integrator: Literal["rk4", "euler"] = "rk4"
    substeps: Int(gt=0, le=1000) = 10


@dataclass(frozen=True)
class DmpcConfig:
    """A DMPC simulation of built blocks (the scenario layer builds it): the closed-loop model
    ``plant`` (its law holds the curve), the OCP, the loop's options."""

    plant: ClosedLoopPlant
    initial_positions: np.ndarray  # (N, 2), m
    duration: float = 40.0  # s
    ocp: OcpSettings = OcpSettings()
    loop: DmpcLoop = DmpcLoop()
    admm: AdmmSettings = AdmmSettings()
    comm_range: float = 1.5  # R, m
    radius: float = 0.3  # r, m (collision: |xi_i - xi_j| < 2 r)
    noise_sigma: float = 0.0  # m, per measured coordinate
    integration: PlantIntegration = PlantIntegration()
    seed: int = 0

    @property
    def cycles(self) -> int:
        return int(round(self.duration / self.ocp.dt))

    @property
    def curve(self):
        return self.plant.law.curve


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


@dataclass
class _SolveLog:
    """Every solve of a run, appended per ADMM iteration (or per central solve)."""

    cycle: list = field(default_factory=list)
    robot: list = field(default_factory=list)
    iteration: list = field(default_factory=list)
    time: list = field(default_factory=list)
    success: list = field(default_factory=list)
    status: list = field(default_factory=list)
    batched: bool = False

    def add(self, cycle: int, robots, iteration: int, times, success, status, batched: bool) -> None:
        count = len(robots)
        self.cycle.extend([cycle] * count)
        self.robot.extend(robots)
        self.iteration.extend([iteration] * count)
        self.time.extend(np.asarray(times, dtype=float).tolist())
        self.success.extend(np.asarray(success, dtype=bool).tolist())
        self.status.extend(status)
        self.batched = self.batched or batched

    def before(self, cycles: int) -> "_SolveLog":
        keep = [c < cycles for c in self.cycle]
        pick = lambda values: [v for v, ok in zip(values, keep) if ok]  # noqa: E731
        return _SolveLog(pick(self.cycle), pick(self.robot), pick(self.iteration), pick(self.time),
                         pick(self.success), pick(self.status), self.batched)


def _centralized_theta(central, backend, measured, previous, config: DmpcConfig, log: _SolveLog, cycle: int):
    """One solve of (5.8) for everyone; on failure everyone keeps the last theta."""
    n_robots = previous.shape[0]
    rows, cols = neighbour_pairs(measured[:, :2], config.comm_range)
    counts = np.bincount(np.concatenate([rows, cols]), minlength=n_robots)
    params = np.concatenate([measured.ravel(), pair_mask(n_robots, rows, cols)])[None]
    result = backend.solve(central, params, previous.reshape(1, -1))
    log.add(cycle, [-1], 0, result.solve_time_s, result.success, result.status, result.batched)
    if not result.success[0]:
        return previous, counts, n_robots
    theta = np.clip(result.theta[0].reshape(n_robots, 2), -config.ocp.theta_max, config.ocp.theta_max)
    return theta, counts, 0


class _Stopped(Exception):
    """Raised between ADMM iterations when a stop was requested: the cycle is dropped."""


def _distributed_theta(problem_for, backend, measured, previous, config: DmpcConfig, log: _SolveLog, cycle: int,
                       should_stop=None):
    """Algorithm 4.1, lines 5-17, all agents at once; messages routed by array gathers."""
    n_robots = previous.shape[0]
    nb = neighbourhood(measured[:, :2], config.comm_range)
    agents = start_cycle(nb.slots, nb.gather(measured), nb.gather(previous), config.ocp.rho, config.admm.admm_reset)
    any_success = np.zeros(n_robots, dtype=bool)
    own_z = previous
    for iteration in range(config.admm.admm_iterations):
        agents, sent_theta, sent_y, report = propose(agents, problem_for, backend)
        any_success |= report.success
        log.add(cycle, range(n_robots), iteration, report.solve_time_s, report.success, report.status, report.batched)
        own_z = fuse(agents, nb.route(sent_theta), nb.route(sent_y))
        agents = update_duals(agents, nb.gather(own_z))
        if should_stop is not None and should_stop():
            raise _Stopped
    theta = applied_theta(agents, own_z, config.admm.apply, config.ocp.theta_max)
    # A robot none of whose solves succeeded this cycle keeps its last applied theta.
    bad = ~any_success | ~np.all(np.isfinite(theta), axis=1)
    theta[bad] = previous[bad]
    return theta, nb.counts, int(bad.sum())


def simulate_dmpc(
    config: DmpcConfig,
    backend: SolverBackend,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> DmpcTrace:
    """Simulate; ``progress(done, total)`` after each cycle; ``should_stop()`` checked after each
    cycle and each ADMM iteration (a Ctrl-C handler can set it: Ipopt swallows SIGINT inside a
    solve); a cycle stopped part-way is dropped."""
    rng = np.random.default_rng(config.seed)
    dynamics = config.plant
    law = dynamics.law
    ocp = config.ocp
    n_robots = config.initial_positions.shape[0]
    cycles = config.cycles
    dt = ocp.dt
    substeps, integrator = config.integration.substeps, config.integration.integrator
    substep_times = (np.arange(substeps) + 1) * (dt / substeps)

    local_problems: dict[int, object] = {}

    def problem_for(n_neighbours: int):
        """Each local NLP structure is built once per neighbour count and reused."""
        if n_neighbours not in local_problems:
            local_problems[n_neighbours] = build_local_problem(dynamics, ocp, n_neighbours)
        return local_problems[n_neighbours]

    central = build_central_problem(dynamics, ocp, n_robots) if config.loop.mode == "centralized" else None

    state = dynamics.initial_state(config.initial_positions)
    theta = np.tile(np.asarray(ocp.theta_d, dtype=float), (n_robots, 1))  # before the first solve

    positions = np.empty((cycles + 1, n_robots, 2))
    velocities = np.zeros((cycles + 1, n_robots, 2))
    thetas = np.empty((cycles, n_robots, 2))
    counts = np.zeros((cycles, n_robots), dtype=int)
    min_distance_t = np.empty(cycles + 1)
    log = _SolveLog()
    contacts = ContactLog(2 * config.radius)
    fallbacks = field_fallbacks = 0

    positions[0] = state[:, :2]
    if state.shape[1] == 4:
        velocities[0] = state[:, 2:4]
    min_distance_t[0] = contacts.instant(state[:, :2], 0.0)

    start = time.perf_counter()
    completed = 0
    interrupted = False
    try:
        for cycle in range(cycles):
            measured = state.copy()
            if config.noise_sigma > 0:
                measured[:, :2] += rng.normal(0.0, config.noise_sigma, size=(n_robots, 2))
            if central is not None:
                theta, counts[cycle], fell_back = _centralized_theta(central, backend, measured, theta, config, log, cycle)
            else:
                theta, counts[cycle], fell_back = _distributed_theta(problem_for, backend, measured, theta, config, log,
                                                                     cycle, should_stop)
            fallbacks += fell_back
            thetas[cycle] = theta

            steps = dynamics.trajectory(state, theta, dt, substeps, integrator)  # (substeps, N, d)
            velocity = steps[-1, :, 2:4] if steps.shape[2] == 4 else law.velocity(steps[-1, :, :2], theta)
            # Where the field is not finite (alpha undefined there: log(x) at x <= 0, ...), a robot
            # is held where it was for the cycle, counted; no NaN reaches a state or W.
            held = ~(np.all(np.isfinite(steps), axis=(0, 2)) & np.all(np.isfinite(velocity), axis=1)
                     & np.isfinite(config.curve.alpha(steps[-1, :, :2])))
            if held.any():
                steps[:, held] = state[held]
                velocity[held] = 0.0
                if state.shape[1] == 4:
                    steps[:, held, 2:4] = 0.0
                field_fallbacks += int(held.sum())
            state = steps[-1]
            min_distance_t[cycle + 1] = contacts.blocks(steps[None, :, :, :2], cycle * dt + substep_times[None])[0]
            positions[cycle + 1] = state[:, :2]
            velocities[cycle + 1] = velocity
            completed = cycle + 1
            if progress is not None:
                progress(completed, cycles)
            if should_stop is not None and should_stop():
                interrupted = completed < cycles
                break
    except (KeyboardInterrupt, _Stopped):  # Ctrl-C: keep what was finished, the caller saves it
        interrupted = True
    wall = time.perf_counter() - start

    # Drop the cycle that was under way when interrupted (nothing of it was recorded).
    log = log.before(completed)
    return DmpcTrace(
        t=np.arange(completed + 1) * dt,
        position=positions[: completed + 1],
        velocity=velocities[: completed + 1],
        min_pair_distance=min_distance_t[: completed + 1],
        collision_pairs=contacts.pairs,
        first_contact_s=contacts.first_contact_s,
        wall_time_s=wall,
        interrupted=interrupted,
        theta=thetas[:completed],
        W=config.curve.W(positions[: completed + 1]),
        solve_cycle=np.asarray(log.cycle, dtype=int),
        solve_robot=np.asarray(log.robot, dtype=int),
        solve_iteration=np.asarray(log.iteration, dtype=int),
        solve_time_s=np.asarray(log.time, dtype=float),
        solve_success=np.asarray(log.success, dtype=bool),
        solve_status=list(log.status),
        solve_batched=log.batched,
        fallbacks=fallbacks,
        field_fallbacks=field_fallbacks,
        neighbour_counts=counts[:completed],
    )
