"""The OCP solver backends behind :class:`~curvetrack.mpc.solution.SolverBackend`, by name.

``"ipopt"`` (the dissertation's stack, CasADi + Ipopt with exact Hessians) is the reference;
``"fast"`` (:mod:`curvetrack.mpc.fast`) solves the same problems by projected Newton in
compiled C, a whole batch per call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import casadi as ca
import numpy as np

from curvetrack.mpc.problem import ParametricProblem
from curvetrack.mpc.solution import BatchSolution, SolverBackend, solve_groups
from curvetrack.params import Int, Params

__all__ = ["BatchSolution", "SolverBackend", "SolverSettings", "IpoptBackend", "backend_for", "make_backend", "solve_groups",
           "BACKENDS", "resolve_solver"]


class SolverSettings(Params):
    """Which backend solves the local problems, and Ipopt's iteration limit per solve.

    ``"auto"`` (the default): ``"fast"`` where a C compiler is present, else ``"ipopt"`` (with
    one warning line); the dissertation's scenario files name ``"ipopt"``, the reference."""

    solver: Literal["auto", "ipopt", "fast"] = "auto"
    max_iter: Int(gt=0, le=100000) = 200


_IPOPT_SUCCESS = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}


@dataclass
class IpoptBackend:
    """CasADi ``nlpsol`` with Ipopt, one solver object built per problem structure and reused."""

    max_iter: int = SolverSettings().max_iter
    tol: float = 1e-8
    max_wall_time: float | None = None  # s per solve (Ipopt's own limit; a time budget sets it)
    name: str = "ipopt"
    _solvers: dict = field(default_factory=dict, repr=False)

    def _solver(self, problem: ParametricProblem) -> ca.Function:
        entry = self._solvers.get(id(problem))
        if entry is None or entry[0] is not problem:
            nlp = {"x": problem.theta, "p": problem.param, "f": problem.cost}
            if problem.constraints is not None:  # g >= 0 (the obstacles' hard constraints)
                nlp["g"] = problem.constraints
            options = {
                "ipopt.print_level": 0,
                "ipopt.sb": "yes",
                "ipopt.max_iter": self.max_iter,
                "ipopt.tol": self.tol,
                "print_time": False,
                "error_on_fail": False,
            }
            if self.max_wall_time is not None:
                options["ipopt.max_wall_time"] = float(self.max_wall_time)
            entry = (problem, ca.nlpsol("local", "ipopt", nlp, options))
            self._solvers[id(problem)] = entry
        return entry[1]

    def prepare(self, problem: ParametricProblem) -> None:
        """Create the problem's solver now, outside any cycle."""
        self._solver(problem)

    def solve(self, problem, params, theta0, bounds=None):
        """``bounds``: optional per-instance (lb, ub), each (B, n_theta); default the problem's."""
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
        lower, upper = (np.broadcast_to(problem.lb, theta0.shape), np.broadcast_to(problem.ub, theta0.shape)) \
            if bounds is None else (np.atleast_2d(bounds[0]), np.atleast_2d(bounds[1]))
        for b in range(count):
            start = time.perf_counter()
            try:
                bounds_g = {} if problem.constraints is None else {"lbg": 0.0, "ubg": np.inf}
                out = solver(x0=np.clip(theta0[b], lower[b], upper[b]), p=params[b], lbx=lower[b], ubx=upper[b],
                             **bounds_g)
                stats = solver.stats()
                iterations[b] = stats.get("iter_count", -1)
                theta[b] = np.clip(np.asarray(out["x"]).ravel(), lower[b], upper[b])  # Ipopt relaxes bounds by ~1e-8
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
    from curvetrack.mpc.fast import (
        FastBackend,  # compiles C on first use; import only when asked
    )

    return FastBackend(**options)


BACKENDS = {"ipopt": IpoptBackend, "fast": _fast}


def make_backend(name: str, **options) -> SolverBackend:
    if name not in BACKENDS:
        raise ValueError(f"unknown solver {name!r} (known: {', '.join(BACKENDS)})")
    return BACKENDS[name](**options)


def resolve_solver(name: str) -> tuple[str, str | None]:
    """The backend ``name`` stands for, and why if it is not the one asked for: ``"auto"`` is
    ``"fast"`` where its C compiler and sources are present, else ``"ipopt"``."""
    if name != "auto":
        return name, None
    from curvetrack.mpc.fast import CompileError, require_sources

    try:
        require_sources()
    except CompileError as error:
        return "ipopt", f"solver \"auto\": using Ipopt, slower than \"fast\", which is unavailable here ({error})"
    return "fast", None


def backend_for(settings: SolverSettings) -> SolverBackend:
    """The backend a scenario's ``[mpc] solver, max_iter`` names (``"auto"`` resolved)."""
    return make_backend(resolve_solver(settings.solver)[0], max_iter=settings.max_iter)
