"""``mpc.mode = "centralized"``: one NLP (5.8) for every robot's θ each cycle, solved by the
scenario's backend; the repulsion sums the pairs within range (or every pair,
``mpc.central_repulsion = "all"``). On a failed solve every robot keeps its last θ."""

from __future__ import annotations

import numpy as np

from curvetrack.dmpc.strategy import CycleSolves, Footprint, StrategyStep, ThetaStrategy, neighbour_counts, register
from curvetrack.mpc.problem import OcpSettings, build_central_problem, pair_mask

__all__ = ["CentralizedMpc"]


@register("centralized")
class CentralizedMpc(ThetaStrategy):
    """(5.8) for ``count`` robots of the closed-loop model ``plant``; ``central_repulsion`` the
    pairs the repulsion sums; ``time_budget`` [s] becomes the backend's wall-time limit per
    solve where it has one (Ipopt's ``max_wall_time``)."""

    def __init__(self, plant, count: int, ocp: OcpSettings, backend, comm_range: float,
                 central_repulsion: str = "neighbours", time_budget=None, obstacles=None):
        self.plant, self.ocp, self.backend = plant, ocp, backend
        self.obstacles = obstacles if obstacles is not None and len(obstacles) else None
        self.rows, self.comm_range, self.central_repulsion = int(count), float(comm_range), central_repulsion
        self.problem = build_central_problem(plant, ocp, self.rows)
        if time_budget is not None and getattr(backend, "max_wall_time", False) is None:
            backend.max_wall_time = time_budget  # the one solve of a cycle gets the budget
        prepare = getattr(backend, "prepare", None)  # a backend's optional hook: build its solver now
        if prepare is not None:
            prepare(self.problem)

    @classmethod
    def from_blocks(cls, blocks, backend, links) -> "CentralizedMpc":
        return cls(blocks.plant, blocks.count, blocks.ocp, backend, blocks.comm_range, blocks.loop.central_repulsion,
                   blocks.time_budget, blocks.obstacles)

    @classmethod
    def footprint(cls, count, steps, neighbours, solver, admm_iterations) -> Footprint:
        pairs = count * (count - 1) / 2
        return Footprint(solves_per_cycle=1, problem_bytes=3e4 * pairs * steps, build_seconds=1.3e-3 * pairs * steps,
                         solve_scale=count, memory_keys="robots.count, mpc.horizon (centralized)")

    def initial_theta(self) -> np.ndarray:
        return np.tile(np.asarray(self.ocp.theta_d, dtype=float), (self.rows, 1))

    def step(self, cycle, measured, theta, should_stop=None) -> StrategyStep:
        n = self.rows
        rows, cols, counts = neighbour_counts(measured, self.comm_range)
        if self.central_repulsion == "all":
            rows, cols = np.triu_indices(n, 1)
        blocks = [measured.ravel(), pair_mask(n, rows, cols)]
        if self.obstacles is not None:
            centres, known = self.obstacles.horizon(measured[:, :2], cycle * self.ocp.dt, self.ocp.dt, self.ocp.steps)
            blocks += [centres[0].ravel(), known.ravel()]
        params = np.concatenate(blocks)[None]
        result = self.backend.solve(self.problem, params, theta.reshape(1, -1))
        solves = CycleSolves().then([-1], 0, result.solve_time_s, result.success, result.status, result.batched)
        if not result.success[0]:
            return StrategyStep(theta.copy(), counts, n, solves)
        applied = np.clip(result.theta[0].reshape(n, 2), -self.ocp.theta_max, self.ocp.theta_max)
        return StrategyStep(applied, counts, 0, solves)
