"""``mpc.mode = "none"``: the law at a fixed θ, no optimisation — the baseline the MPC is measured
against (every robot applies ``[baseline] theta``, default ``mpc.theta_d``, at every cycle)."""

from __future__ import annotations

import numpy as np

from curvetrack.dmpc.strategy import Footprint, StrategyStep, ThetaStrategy, neighbour_counts, register

__all__ = ["FixedTheta"]


@register("none")
class FixedTheta(ThetaStrategy):
    """Every one of ``count`` robots applies ``theta`` (2,); its neighbours within
    ``comm_range`` are still counted, for the record."""

    def __init__(self, theta, count: int, comm_range: float):
        self.theta = np.asarray(theta, dtype=float)
        self.rows, self.comm_range = int(count), float(comm_range)

    @classmethod
    def from_blocks(cls, blocks, backend, links) -> "FixedTheta":
        theta = blocks.ocp.theta_d if blocks.baseline_theta is None else blocks.baseline_theta
        return cls(theta, blocks.count, blocks.comm_range)

    @classmethod
    def footprint(cls, count, steps, neighbours, solver, admm_iterations) -> Footprint:
        return Footprint(solves_per_cycle=0, problem_bytes=0.0, build_seconds=0.0)

    def initial_theta(self) -> np.ndarray:
        return np.tile(self.theta, (self.rows, 1))

    def step(self, cycle, measured, theta, should_stop=None) -> StrategyStep:
        return StrategyStep(np.tile(self.theta, (self.rows, 1)), neighbour_counts(measured, self.comm_range)[2])
