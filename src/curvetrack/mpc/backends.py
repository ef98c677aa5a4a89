"""OCP solver backends behind one small interface.

A backend solves a batch of instances of one :class:`~curvetrack.mpc.problem.ParametricProblem`
(same structure, different parameters and initial guesses) and reports, per instance, the
solution, its cost, whether it succeeded, a status string and the solve time. The simulation
never applies a solution whose ``success`` is False or that is not finite: see
:mod:`curvetrack.admm.agent` and :mod:`curvetrack.sim.dmpc` for the fallback.

``"ipopt"`` (the dissertation's stack, CasADi + Ipopt with exact Hessians) is the reference;
``"fast"`` (:mod:`curvetrack.mpc.fast`) solves the same problems by projected Newton in
compiled C, a whole batch per call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.mpc.problem import ParametricProblem

__all__ = ["BatchSolution", "SolverBackend", "IpoptBackend", "make_backend", "solve_groups", "BACKENDS"]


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

    def solve(self, problem: ParametricProblem, params: np.ndarray, theta0: np.ndarray) -> BatchSolution:
        """Solve instances: params (B, n_param), initial guesses theta0 (B, n_theta)."""


def solve_groups(backend: SolverBackend, groups: list) -> list[BatchSolution]:
    """Solve [(problem, params, theta0), ...] of several structures: in one call when the backend
    can (``backend.solve_groups``, e.g. the fast backend), else one ``solve`` per group."""
    many = getattr(backend, "solve_groups", None)
    if many is not None:
        return many(groups)
    return [backend.solve(problem, params, theta0) for problem, params, theta0 in groups]


_IPOPT_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass
class IpoptBackend:
    """CasADi ``nlpsol`` with Ipopt, one solver object built per problem structure and reused."""

    max_iter: int = 200
    tol: float = 1e-8
    name: str = "ipopt"
    _solvers: dict = field(default_factory=dict, repr=False)

    def _solver(self, problem: ParametricProblem) -> ca.Function:
        entry = self._solvers.get(id(problem))
        if entry is None or entry[0] is not problem:
            nlp = {"x": problem.theta, "p": problem.param, "f": problem.cost}
            options = {
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.max_iter": self.max_iter,
                "ipopt.tol": self.tol,
                "print_time": False,
                "error_on_fail": False,
            }
            entry = (problem, ca.nlpsol("local", "ipopt", nlp, options))
            self._solvers[id(problem)] = entry
        return entry[1]

    def solve(self, problem, params, theta0):
        solver = self._solver(problem)
        params = np.atleast_2d(np.asarray(params, dtype=float))
        theta0 = np.atleast_2d(np.asarray(theta0, dtype=float))
        count = params.shape[0]
        theta = np.empty((count, problem.n_theta))
        cost = np.empty(count)
        success = np.zeros(count, dtype=bool)
        status: list[str] = []
        times = np.empty(count)
        iterations = np.full(count, -1)
        for b in range(count):
            start = time.perf_counter()
            try:
                out = solver(x0=theta0[b], p=params[b], lbx=problem.lb, ubx=problem.ub)
                stats = solver.stats()
                iterations[b] = stats.get("iter_count", -1)
                theta[b] = np.clip(np.asarray(out["x"]).ravel(), problem.lb, problem.ub)  # Ipopt relaxes bounds by ~1e-8
                cost[b] = float(out["f"])
                state = str(stats.get("return_status", "unknown"))
            except RuntimeError as error:  # an evaluation error inside CasADi/Ipopt
                theta[b], cost[b], state = np.nan, np.nan, f"exception: {error}".splitlines()[0]
            times[b] = time.perf_counter() - start
            finite = bool(np.all(np.isfinite(theta[b])) and np.isfinite(cost[b]))
            success[b] = finite and state in _IPOPT_SUCCESS
            status.append(state if finite else f"{state} (non-finite)")
        return BatchSolution(theta, cost, success, tuple(status), times, iterations=iterations)


def _fast(**options) -> SolverBackend:
    from curvetrack.mpc.fast import FastBackend  # compiles C on first use; import only when asked

    return FastBackend(**options)


BACKENDS = {"ipopt": IpoptBackend, "fast": _fast}


def make_backend(name: str, **options) -> SolverBackend:
    if name not in BACKENDS:
        raise ValueError(f"unknown solver {name!r} (known: {', '.join(BACKENDS)})")
    return BACKENDS[name](**options)
