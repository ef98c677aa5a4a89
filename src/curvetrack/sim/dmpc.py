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
from scipy.spatial import cKDTree

from curvetrack.admm.agent import (
    ApplyRule,
    ResetRule,
    applied_theta,
    fuse,
    neighbour_pairs,
    neighbourhood,
    propose,
    start_cycle,
    update_duals,
)
from curvetrack.curves.planar import PlanarCurve
from curvetrack.dynamics.planar import Integrator, make_dynamics
from curvetrack.fields.planar import Convergence, ParameterizedFieldLaw
from curvetrack.mpc.backends import SolverBackend
from curvetrack.mpc.problem import OcpSettings, build_central_problem, build_local_problem, pair_mask

__all__ = ["DmpcConfig", "DmpcTrace", "simulate_dmpc"]

Mode = Literal["distributed", "centralized"]


@dataclass(frozen=True)
class DmpcConfig:
    """A fully resolved DMPC simulation (the scenario layer builds it)."""

    curve: PlanarCurve
    initial_positions: np.ndarray  # (N, 2), m
    duration: float = 40.0  # s
    dynamics: str = "single"  # "single" | "double"
    kv: float = 2.0
    convergence: Convergence = "tanh"
    ocp: OcpSettings = field(default_factory=OcpSettings)
    mode: Mode = "distributed"
    comm_range: float = 1.5  # R, m
    radius: float = 0.3  # r, m (collision: |xi_i - xi_j| < 2 r)
    admm_iterations: int = 5
    apply: ApplyRule = "theta_ii"
    admm_reset: ResetRule = "zero"
    noise_sigma: float = 0.0  # m, per measured coordinate
    integrator: Integrator = "rk4"
    substeps: int = 10
    seed: int = 0

    @property
    def cycles(self) -> int:
        return int(round(self.duration / self.ocp.dt))


@dataclass
class DmpcTrace:
    """What one simulation recorded. T = cycles + 1 samples at t = k dt."""

    t: np.ndarray  # (T,)
    position: np.ndarray  # (T, N, 2) true positions
    velocity: np.ndarray  # (T, N, 2)
    theta: np.ndarray  # (T-1, N, 2) applied each cycle
    W: np.ndarray  # (T,) (5.7) on the true positions
    solve_cycle: np.ndarray  # (S,) cycle of each local solve
    solve_robot: np.ndarray  # (S,) robot (-1: the centralized problem)
    solve_iteration: np.ndarray  # (S,)
    solve_time_s: np.ndarray  # (S,)
    solve_success: np.ndarray  # (S,) bool
    solve_status: list[str]
    solve_batched: bool
    collision_pairs: list[tuple[int, int]]  # pairs ever closer than 2 r (true positions)
    first_contact_s: dict  # "i-j" -> time of first contact
    min_pair_distance: float
    min_pair_distance_t: np.ndarray  # (T,) minimum over pairs at each sample
    wall_time_s: float  # the simulation loop
    fallbacks: int  # robots x cycles in which theta fell back to the last good value
    neighbour_counts: np.ndarray  # (T-1, N)
    interrupted: bool = False  # stopped by Ctrl-C: the arrays hold the finished cycles


def _min_distance_and_contacts(positions: np.ndarray, contact: float) -> tuple[float, np.ndarray]:
    """Smallest pair distance and the pairs closer than ``contact`` (k-d tree, linear in N)."""
    if positions.shape[0] < 2:
        return np.inf, np.zeros((0, 2), dtype=int)
    tree = cKDTree(positions)
    distance, _ = tree.query(positions, k=2)
    close = tree.query_pairs(contact * (1 - 1e-12), output_type="ndarray")
    return float(distance[:, 1].min()), close


def simulate_dmpc(
    config: DmpcConfig,
    backend: SolverBackend,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> DmpcTrace:
    """Simulate; ``progress(done, total)`` after each cycle; ``should_stop()`` checked after each
    cycle (a Ctrl-C handler can set it: Ipopt swallows SIGINT inside a solve)."""
    rng = np.random.default_rng(config.seed)
    law = ParameterizedFieldLaw(config.curve, convergence=config.convergence)
    dynamics = make_dynamics(config.dynamics, law, kv=config.kv)
    ocp = config.ocp
    n_robots = config.initial_positions.shape[0]
    cycles = config.cycles
    dt = ocp.dt
    h = dt / config.substeps
    contact = 2 * config.radius

    local_problems: dict[int, object] = {}

    def problem_for(n_neighbours: int):
        if n_neighbours not in local_problems:
            local_problems[n_neighbours] = build_local_problem(dynamics, ocp, n_neighbours)
        return local_problems[n_neighbours]

    central = build_central_problem(dynamics, ocp, n_robots) if config.mode == "centralized" else None

    state = dynamics.initial_state(config.initial_positions)
    theta = np.tile(np.asarray(ocp.theta_d, dtype=float), (n_robots, 1))  # before the first solve

    positions = np.empty((cycles + 1, n_robots, 2))
    velocities = np.empty((cycles + 1, n_robots, 2))
    thetas = np.empty((cycles, n_robots, 2))
    counts = np.zeros((cycles, n_robots), dtype=int)
    min_distance_t = np.empty(cycles + 1)
    solves: dict[str, list] = {k: [] for k in ("cycle", "robot", "iteration", "time", "success", "status")}
    batched = False
    collisions: dict[tuple[int, int], float] = {}
    fallbacks = 0

    def record_sample(k: int, state_now: np.ndarray) -> None:
        positions[k] = state_now[:, :2]
        velocities[k] = state_now[:, 2:4] if state_now.shape[1] == 4 else law.velocity(state_now[:, :2], theta)

    def check_contacts(true_positions: np.ndarray, t_now: float) -> float:
        distance, close = _min_distance_and_contacts(true_positions, contact)
        for i, j in close.tolist():
            collisions.setdefault((min(i, j), max(i, j)), t_now)
        return distance

    record_sample(0, state)
    min_distance_t[0] = check_contacts(state[:, :2], 0.0)
    velocities[0] = state[:, 2:4] if state.shape[1] == 4 else 0.0

    start = time.perf_counter()
    completed = 0
    interrupted = False
    try:
        for cycle in range(cycles):
            measured = state.copy()
            if config.noise_sigma > 0:
                measured[:, :2] += rng.normal(0.0, config.noise_sigma, size=(n_robots, 2))
            previous = theta
            if central is not None:
                rows, cols = neighbour_pairs(measured[:, :2], config.comm_range)
                mask = pair_mask(n_robots, rows, cols)
                counts[cycle] = np.bincount(np.concatenate([rows, cols]), minlength=n_robots)
                result = backend.solve(central, np.concatenate([measured.ravel(), mask])[None], previous.reshape(1, -1))
                batched = batched or result.batched
                ok = bool(result.success[0])
                for key, value in zip(
                    ("cycle", "robot", "iteration", "time", "success", "status"),
                    (cycle, -1, 0, result.solve_time_s[0], ok, result.status[0]),
                ):
                    solves[key].append(value)
                if ok:
                    theta = np.clip(result.theta[0].reshape(n_robots, 2), -ocp.theta_max, ocp.theta_max)
                else:
                    fallbacks += n_robots
            else:
                nb = neighbourhood(measured[:, :2], config.comm_range)
                counts[cycle] = nb.counts
                agents = start_cycle(nb.slots, nb.gather(measured), nb.gather(previous), ocp.rho, config.admm_reset)
                any_success = np.zeros(n_robots, dtype=bool)
                own_z = previous
                for iteration in range(config.admm_iterations):
                    agents, sent_theta, sent_y, report = propose(agents, problem_for, backend)
                    any_success |= report.success
                    batched = batched or report.batched
                    solves["cycle"].extend([cycle] * n_robots)
                    solves["robot"].extend(range(n_robots))
                    solves["iteration"].extend([iteration] * n_robots)
                    solves["time"].extend(report.solve_time_s.tolist())
                    solves["success"].extend(report.success.tolist())
                    solves["status"].extend(report.status)
                    own_z = fuse(agents, nb.route(sent_theta), nb.route(sent_y))
                    agents = update_duals(agents, nb.gather(own_z))
                theta = applied_theta(agents, own_z, config.apply, ocp.theta_max)
                bad = ~any_success | ~np.all(np.isfinite(theta), axis=1)
                theta[bad] = previous[bad]
                fallbacks += int(bad.sum())
            thetas[cycle] = theta

            for sub in range(config.substeps):
                state = dynamics.step(state, theta, h, 1, config.integrator)
                distance = check_contacts(state[:, :2], cycle * dt + (sub + 1) * h)
            min_distance_t[cycle + 1] = distance
            record_sample(cycle + 1, state)
            completed = cycle + 1
            if progress is not None:
                progress(cycle + 1, cycles)
            if should_stop is not None and should_stop():
                interrupted = completed < cycles
                break
    except KeyboardInterrupt:  # Ctrl-C: keep what was finished, the caller saves it
        interrupted = True
    wall = time.perf_counter() - start

    # Drop the cycle that was under way when interrupted (nothing of it was applied).
    positions, velocities = positions[: completed + 1], velocities[: completed + 1]
    thetas, counts, min_distance_t = thetas[:completed], counts[:completed], min_distance_t[: completed + 1]
    keep = np.asarray(solves["cycle"], dtype=int) < completed
    solves = {k: [v for v, ok in zip(values, keep) if ok] for k, values in solves.items()}
    finite = min_distance_t[np.isfinite(min_distance_t)]
    return DmpcTrace(
        t=np.arange(completed + 1) * dt,
        position=positions,
        velocity=velocities,
        theta=thetas,
        W=config.curve.W(positions),
        solve_cycle=np.asarray(solves["cycle"], dtype=int),
        solve_robot=np.asarray(solves["robot"], dtype=int),
        solve_iteration=np.asarray(solves["iteration"], dtype=int),
        solve_time_s=np.asarray(solves["time"], dtype=float),
        solve_success=np.asarray(solves["success"], dtype=bool),
        solve_status=list(solves["status"]),
        solve_batched=batched,
        collision_pairs=sorted(collisions),
        first_contact_s={f"{i}-{j}": t for (i, j), t in sorted(collisions.items())},
        min_pair_distance=float(finite.min()) if len(finite) else float("inf"),
        min_pair_distance_t=min_distance_t,
        wall_time_s=wall,
        fallbacks=fallbacks,
        neighbour_counts=counts,
        interrupted=interrupted,
    )
