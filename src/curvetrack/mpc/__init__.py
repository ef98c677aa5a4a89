"""MPC costs, parametric local/central problems and solver backends (Ch. 4)."""

from curvetrack.mpc.backends import (
    BatchSolution,
    IpoptBackend,
    SolverBackend,
    make_backend,
)
from curvetrack.mpc.costs import AvoidanceSettings, repulsion
from curvetrack.mpc.problem import (
    OcpSettings,
    ParametricProblem,
    build_central_problem,
    build_local_problem,
)

__all__ = [
    "AvoidanceSettings",
    "BatchSolution",
    "IpoptBackend",
    "OcpSettings",
    "ParametricProblem",
    "SolverBackend",
    "build_central_problem",
    "build_local_problem",
    "make_backend",
    "repulsion",
]
