"""The interface every OCP solver backend implements, and what it returns.

A backend solves a batch of instances of one :class:`~curvetrack.mpc.problem.ParametricProblem`
(same structure, different parameters and initial guesses) and reports, per instance, the
solution, its cost, whether it succeeded, a status string and the solve time. The simulation
never applies a solution whose ``success`` is False or that is not finite: see
:mod:`curvetrack.admm.agent` and :mod:`curvetrack.sim.dmpc` for the fallback. Implementations:
:mod:`curvetrack.mpc.backends` (Ipopt, the reference) and :mod:`curvetrack.mpc.fast`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from curvetrack.mpc.problem import ParametricProblem

__all__ = ["BatchSolution", "SolverBackend", "solve_groups"]


@dataclass(frozen=True)
class BatchSolution:
    """Solutions of B instances of one problem."""

    theta: np.ndarray  # (B, n_theta)
    cost: np.ndarray  # (B,)
    success: np.ndarray  # (B,) bool; False also when the result is not finite
    status: tuple[str, ...]  # (B,)
    solve_time_s: np.ndarray  # (B,) wall time per instance
    batched: bool = False  # True when solve_time_s is a batch time divided by B
    iterations: np.ndarray | None = None  # (B,) solver iterations, where the backend reports them


@runtime_checkable
class SolverBackend(Protocol):
    name: str

    def solve(self, problem: ParametricProblem, params: np.ndarray, theta0: np.ndarray, bounds=None) -> BatchSolution:
        """Solve instances: params (B, n_param), initial guesses theta0 (B, n_theta); ``bounds``
        optionally (lb, ub), each (B, n_theta), in place of the problem's own."""


def solve_groups(backend: SolverBackend, groups: list) -> list[BatchSolution]:
    """Solve [(problem, params, theta0[, bounds]), ...] of several structures: in one call when the
    backend can (``backend.solve_groups``, e.g. the fast backend), else one ``solve`` per group."""
    many = getattr(backend, "solve_groups", None)
    if many is not None:
        return many(groups)
    return [backend.solve(*group) if len(group) == 3 or group[3] is None else backend.solve(*group[:3], bounds=group[3])
            for group in groups]
