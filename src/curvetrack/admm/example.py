"""The ADMM example of Sec. 2.6.1, (2.35)-(2.37): three agents, global consensus on x = [chi_1, chi_2].

    f(x) = (chi_1 - 1)^2 + (chi_2 - 3)^2 + (chi_1 - 6)^2 + (chi_1 - chi_2)^2,

split as f_1 = (chi_11 - 1)^2 + (chi_11 - chi_12)^2 / 3, f_2 = (chi_22 - 3)^2 + ..., f_3 =
(chi_31 - 6)^2 + .... Agent 2 is the fusion centre. Its true optimum is x* = (3.4, 3.2)
(grad f = 0: 3 chi_1 - chi_2 = 7, 2 chi_2 - chi_1 = 3). Each x-update is solved with the
reference backend (CasADi + Ipopt), as in the dissertation; z uses the same consensus mean
(2.33) as the DMPC agents.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from curvetrack.admm.agent import consensus_mean
from curvetrack.mpc.backends import SolverBackend, make_backend
from curvetrack.mpc.problem import ParametricProblem
from curvetrack.storage import atomic_path

__all__ = ["AdmmExampleResult", "run_admm_example", "TRUE_OPTIMUM"]

TRUE_OPTIMUM = np.array([3.4, 3.2])
_TARGETS = ((0, 1.0), (1, 3.0), (0, 6.0))  # agent i: (component of x, target)


@dataclass(frozen=True)
class AdmmExampleResult:
    rho: float
    x: np.ndarray  # (K+1, 3, 2) local variables, x[0] = 0
    y: np.ndarray  # (K+1, 3, 2) multipliers
    z: np.ndarray  # (K+1, 2) global variable

    def to_json(self) -> dict:
        return {
            "rho": self.rho,
            "iterations": int(self.z.shape[0] - 1),
            "x": self.x[-1].tolist(),
            "y": self.y[-1].tolist(),
            "z": self.z[-1].tolist(),
            "true_optimum": TRUE_OPTIMUM.tolist(),
            "error_z": float(np.linalg.norm(self.z[-1] - TRUE_OPTIMUM)),
        }


def _local_problem(agent: int, rho: float) -> ParametricProblem:
    """(2.37): f_i(x_i) + y_i^T (x_i - z) + rho/2 |x_i - z|^2; parameters p = [y_i, z]."""
    x = ca.SX.sym("x", 2)
    y, z = ca.SX.sym("y", 2), ca.SX.sym("z", 2)
    component, target = _TARGETS[agent]
    cost = (x[component] - target) ** 2 + (x[0] - x[1]) ** 2 / 3
    cost += ca.dot(y, x - z) + rho / 2 * ca.sumsqr(x - z)
    big = np.full(2, np.inf)
    return ParametricProblem("admm-example", agent, None, x, ca.vertcat(y, z), cost, -big, big)


def run_admm_example(rho: float = 1.0, iterations: int = 20, backend: SolverBackend | None = None) -> AdmmExampleResult:
    """Iterate (2.32)-(2.34) from all-zero variables."""
    backend = backend or make_backend("ipopt")
    problems = [_local_problem(i, rho) for i in range(3)]
    x = np.zeros((iterations + 1, 3, 2))
    y = np.zeros((iterations + 1, 3, 2))
    z = np.zeros((iterations + 1, 2))
    everyone = np.ones((1, 3), dtype=bool)
    for k in range(iterations):
        for i in range(3):  # x-update (2.32), each agent on its own
            result = backend.solve(problems[i], np.concatenate([y[k, i], z[k]])[None], x[k, i][None])
            if not result.success[0]:
                raise RuntimeError(f"ADMM example: agent {i + 1} failed at iteration {k + 1}: {result.status[0]}")
            x[k + 1, i] = result.theta[0]
        # Agents 1 and 3 send x_i, y_i to the fusion centre (agent 2), which forms z (2.33).
        z[k + 1] = consensus_mean(x[k + 1][None], y[k][None], everyone, rho)[0]
        y[k + 1] = y[k] + rho * (x[k + 1] - z[k + 1])  # (2.34)
    return AdmmExampleResult(rho=rho, x=x, y=y, z=z)


def plot_admm_example(result: AdmmExampleResult, path) -> None:
    """Figs. 2.7/2.8: (a) local and global variables, (b) multipliers, per iteration."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.arange(result.z.shape[0])
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10, 3.8))
    styles = ("-", "--")
    for c in range(2):
        for i in range(3):
            ax_a.plot(k, result.x[:, i, c], styles[c], lw=1, label=f"chi_{i + 1}{c + 1}")
            ax_b.plot(k, result.y[:, i, c], styles[c], lw=1, label=f"y_{i + 1}{c + 1}")
        ax_a.plot(k, result.z[:, c], "k" + styles[c], lw=2, label=f"z_{c + 1}")
        ax_a.axhline(TRUE_OPTIMUM[c], color="grey", lw=0.6, ls=":")
    ax_a.set_title(f"(a) variables, rho = {result.rho:g}")
    ax_b.set_title("(b) Lagrange multipliers")
    for ax in (ax_a, ax_b):
        ax.set_xlabel("iteration")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=3)
    fig.tight_layout()
    with atomic_path(path) as temporary:
        fig.savefig(temporary, dpi=110, format="png")
    plt.close(fig)
