"""The closed loop of the parameterized (distributed) MPC, Sec. 5.2.

Every MPC cycle (dt): measure positions (with localisation noise), let the controller
(:class:`~curvetrack.admm.controller.DmpcController`, the same one a user's loop calls) choose
theta for every robot — centralized (5.8), one NLP for all, or distributed (Algorithm 4.1),
ADMM among neighbours — then integrate the true plant over dt with theta held, checking
collisions on the true positions at every integration sub-step.

State is arrays with a leading robots axis; the only per-robot work is the local NLP solves,
handed to the backend in one call per ADMM iteration (or per group of equal neighbour counts).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Optional

import numpy as np

from curvetrack.admm.agent import AdmmSettings
from curvetrack.admm.controller import DmpcController, DmpcLoop, Stopped
from curvetrack.admm.network import Fault, FaultSchedule, NetworkSettings, network_for
from curvetrack.dynamics.planar import ClosedLoopPlant
from curvetrack.mpc.problem import OcpSettings
from curvetrack.mpc.solution import SolverBackend
from curvetrack.params import Int, Params
from curvetrack.sim.contacts import ContactLog
from curvetrack.sim.trace import Trace

__all__ = ["DmpcLoop", "PlantIntegration", "DmpcConfig", "DmpcTrace", "simulate_dmpc", "make_controller"]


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
    max_neighbours: Optional[int] = None  # local problems built up front (default: DmpcController's)
    time_budget: Optional[float] = None  # s per cycle for ADMM (None: no budget)
    network: Optional[NetworkSettings] = None  # the communication model (None: every message arrives)
    faults: tuple[Fault, ...] = ()
    network_seed: int = 0  # the network's stream when network.seed is not given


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
    cycle_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # wall time of each controller cycle
    budget_stops: int = 0  # cycles whose ADMM stopped at the time budget
    neighbours_truncated: int = 0  # robot-cycles that lost a neighbour to max_neighbours
    build_time_s: float = 0.0  # building (or loading) the problems, before the loop
    messages_sent: int = 0  # over the network model (0 without one)
    messages_lost: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))  # (T-1, N) by sender
    presumed_dead: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) s, first presumed dead (nan: never)


def make_controller(config: DmpcConfig, backend: SolverBackend) -> DmpcController:
    """The controller of a simulation's configuration (its problems built now), with the
    simulated network when the configuration has a communication model or faults."""
    count = config.initial_positions.shape[0]
    network = network_for(config.network, config.faults, count, config.ocp.dt, config.admm.admm_iterations,
                          config.network_seed)
    return DmpcController(config.plant, count, ocp=config.ocp, loop=config.loop,
                          admm=config.admm, comm_range=config.comm_range, backend=backend,
                          max_neighbours=config.max_neighbours, time_budget=config.time_budget, network=network)


def simulate_dmpc(
    config: DmpcConfig,
    backend: SolverBackend,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    controller: DmpcController | None = None,
) -> DmpcTrace:
    """Simulate; ``progress(done, total)`` after each cycle; ``should_stop()`` checked after each
    cycle and each ADMM iteration (a Ctrl-C handler can set it: Ipopt swallows SIGINT inside a
    solve); a cycle stopped part-way is dropped. Each cycle is one :meth:`DmpcController.step`
    on the measured states (``controller``: a fresh one for ``config`` if not given)."""
    built = time.perf_counter()
    if controller is None:
        controller = make_controller(config, backend)
    build_time = time.perf_counter() - built
    rng = np.random.default_rng(config.seed)
    dynamics = config.plant
    law = dynamics.law
    n_robots = config.initial_positions.shape[0]
    cycles = config.cycles
    dt = config.ocp.dt
    substeps, integrator = config.integration.substeps, config.integration.integrator
    substep_times = (np.arange(substeps) + 1) * (dt / substeps)

    state = dynamics.initial_state(config.initial_positions)
    positions = np.empty((cycles + 1, n_robots, 2))
    velocities = np.zeros((cycles + 1, n_robots, 2))
    thetas = np.empty((cycles, n_robots, 2))
    counts = np.zeros((cycles, n_robots), dtype=int)
    min_distance_t = np.empty(cycles + 1)
    contacts = ContactLog(2 * config.radius)
    field_fallbacks = 0
    fallbacks_before = controller.fallbacks
    faults = FaultSchedule(config.faults, n_robots)
    network = controller.network
    lost_before = len(network.lost_per_cycle) if network is not None else 0

    positions[0] = state[:, :2]
    if state.shape[1] == 4:
        velocities[0] = state[:, 2:4]
    min_distance_t[0] = contacts.instant(state[:, :2], 0.0)

    start = time.perf_counter()
    first_cycle = controller.cycle
    completed = 0
    interrupted = False
    try:
        for cycle in range(cycles):
            measured = state.copy()
            if config.noise_sigma > 0:
                measured[:, :2] += rng.normal(0.0, config.noise_sigma, size=(n_robots, 2))
            theta = controller.step(measured[:, :2], measured[:, 2:4] if measured.shape[1] == 4 else None,
                                    should_stop=should_stop)
            counts[cycle] = controller.last_counts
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
            stopped = faults.stopped(cycle * dt)  # crashed or stuck: the body stays where it is
            if stopped.any():
                steps[:, stopped] = state[stopped]
                velocity[stopped] = 0.0
                if state.shape[1] == 4:
                    steps[:, stopped, 2:4] = 0.0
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
    except (KeyboardInterrupt, Stopped):  # Ctrl-C: keep what was finished, the caller saves it
        interrupted = True
    wall = time.perf_counter() - start

    # The cycles of this run (a controller passed in may have run before); a cycle under way
    # when interrupted recorded nothing.
    log = controller.log.before(first_cycle + completed)
    mine = [c >= first_cycle for c in log.cycle]
    pick = lambda values: [v for v, ok in zip(values, mine) if ok]  # noqa: E731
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
        solve_cycle=np.asarray(pick(log.cycle), dtype=int) - first_cycle,
        solve_robot=np.asarray(pick(log.robot), dtype=int),
        solve_iteration=np.asarray(pick(log.iteration), dtype=int),
        solve_time_s=np.asarray(pick(log.time), dtype=float),
        solve_success=np.asarray(pick(log.success), dtype=bool),
        solve_status=list(pick(log.status)),
        solve_batched=log.batched,
        fallbacks=controller.fallbacks - fallbacks_before,
        field_fallbacks=field_fallbacks,
        neighbour_counts=counts[:completed],
        cycle_time_s=np.asarray(controller.cycle_times_s[first_cycle:first_cycle + completed], dtype=float),
        budget_stops=controller.budget_stops,
        neighbours_truncated=controller.truncated,
        build_time_s=build_time,
        **_network_record(network, lost_before, completed, n_robots),
    )


def _network_record(network, lost_before: int, completed: int, n_robots: int) -> dict:
    """The network's counts over this run's completed cycles (a stopped cycle's are dropped)."""
    if network is None:
        return {"messages_lost": np.zeros((completed, n_robots), dtype=int), "presumed_dead": np.full(n_robots, np.nan)}
    lost = network.lost_per_cycle[lost_before:lost_before + completed]
    return {"messages_sent": int(sum(network.sent_per_cycle[lost_before:lost_before + completed])),
            "messages_lost": np.array(lost, dtype=int).reshape(completed, n_robots),
            "presumed_dead": network.presumed_dead_at.copy()}
