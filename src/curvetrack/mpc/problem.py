"""The parameterized optimal-control problems of Ch. 4, as parametric NLPs over theta.

A problem here is ``min_theta f(theta, p)  s.t.  lb <= theta <= ub``: the law (5.6) is embedded,
so the decision variables are only the parameters theta (constant over the horizon), and each
robot's predicted trajectory is an explicit-Euler rollout of its own closed-loop model
(single shooting; the dissertation's min over (x, theta) has the same optimum since the
trajectories are determined by theta and the initial states).

- :func:`build_local_problem`: robot i's augmented cost (4.9) with (4.23) or (4.29), for a given
  number of neighbours n. Slot 0 is robot i itself, slots 1..n its neighbours. Parameters
  ``p = [x0 (n+1, d), y (n+1, 2), z (n+1, 2)]`` row-major.
- :func:`build_central_problem`: the global problem (5.8) for N robots; ``p = [x0 (N, d),
  mask (N(N-1)/2,)]``, where mask[pair] = 1 if the pair are neighbours this cycle, so the
  same NLP serves every cycle.

With O obstacles (``settings.obstacle_terms``, :class:`~curvetrack.mpc.costs.ObstacleTerms`) both
carry two more parameter blocks: the obstacles' centres over the horizon ``(O, K+1, 2)`` (a moving
obstacle predicted at t0 + k dt) and which robot knows which, ``known`` (O,) for robot i's local
problem (its neighbours' obstacle terms are theirs: no new messages) or (N, O) for the central
one. A hard-constraint problem (``mode = "constraint"``) has ``constraints`` g >= 0.

The horizon integral is a sum of ``dt * stage cost`` over the K = horizon/dt Euler steps,
evaluated at steps 0..K-1 (``quadrature = "left"``, the usual CasADi transcription) or 1..K
(``"right"``, every evaluated state depends on theta).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Optional

import casadi as ca
import numpy as np
from pydantic import model_validator

from curvetrack.dynamics.planar import euler_step_sx
from curvetrack.mpc.costs import AvoidanceSettings, ObstacleTerms, obstacle_penalty, repulsion
from curvetrack.obstacles.geometry import core_distance_sx
from curvetrack.params import (
    FiniteFloat,
    NonNegativeFloat,
    Params,
    PositiveFloat,
    whole_multiple,
)

__all__ = ["OcpWeights", "OcpSettings", "ParametricProblem", "build_local_problem", "build_central_problem", "pair_index", "pair_mask"]

Quadrature = Literal["left", "right"]
MAX_STEPS = 100  # Euler steps over the horizon (docs/reference/limits.md)


class OcpWeights(Params):
    """The OCP's horizon and cost weights (defaults: Sec. 5.2): the cycle ``dt`` [s] and the
    prediction ``horizon`` Delta [s] (a whole number of dt: K = Delta / dt Euler steps), the
    weights eta1, eta2 (theta deviation) and eta3 (repulsion), theta_d, the bound theta_max, the
    ADMM penalty rho, and where the horizon integral is evaluated (``quadrature``)."""

    dt: PositiveFloat = 0.1
    horizon: PositiveFloat = 1.0
    eta1: NonNegativeFloat = 1.0
    eta2: NonNegativeFloat = 2.0
    eta3: NonNegativeFloat = 50.0
    theta_d: tuple[FiniteFloat, FiniteFloat] = (0.5, 0.5)
    theta_max: PositiveFloat = 1.0
    rho: PositiveFloat = 4.0
    quadrature: Quadrature = "left"

    @model_validator(mode="after")
    def _whole_steps(self):
        if not whole_multiple(self.horizon, self.dt):
            raise ValueError(f"horizon: {self.horizon} s is not a whole number of dt = {self.dt} s steps")
        if self.steps > MAX_STEPS:
            raise ValueError(f"horizon: {self.horizon:g} s is {self.steps} steps of dt = {self.dt:g} s; at most "
                             f"{MAX_STEPS} (the NLP grows with every step)")
        if max(abs(v) for v in self.theta_d) > self.theta_max:
            raise ValueError(f"theta_d: {list(self.theta_d)} lies outside the bound theta_max = {self.theta_max:g}")
        return self

    @property
    def steps(self) -> int:
        """K, the Euler steps over the horizon."""
        return int(round(self.horizon / self.dt))


class OcpSettings(OcpWeights):
    """Everything that shapes the OCP: the weights and the avoidance term."""

    avoidance: AvoidanceSettings = AvoidanceSettings()
    obstacle_terms: Optional[ObstacleTerms] = None  # None: no obstacles (the problems of Ch. 4 as they are)

    @property
    def obstacle_count(self) -> int:
        return 0 if self.obstacle_terms is None else self.obstacle_terms.count


@dataclass(frozen=True)
class ParametricProblem:
    """One NLP structure: min_theta cost(theta, p), lb <= theta <= ub; solved for many p.

    ``kind`` "local" (4.9) with ``size`` neighbours, or "central" (5.8) for ``size`` robots."""

    kind: str
    size: int
    settings: OcpSettings | None  # None: not a problem of Ch. 4 (the ADMM example)
    theta: ca.SX
    param: ca.SX
    cost: ca.SX
    lb: np.ndarray
    ub: np.ndarray
    dynamics: object = field(default=None, compare=False, repr=False)  # the closed-loop model rolled out
    constraints: Optional[ca.SX] = field(default=None, compare=False, repr=False)  # g(theta, p) >= 0 (or None)

    @property
    def key(self) -> tuple:
        """What identifies the structure: (kind, dynamics, size, settings)."""
        return (self.kind, getattr(self.dynamics, "name", None), self.size, self.settings)

    @property
    def n_theta(self) -> int:
        return self.theta.numel()

    @property
    def n_param(self) -> int:
        return self.param.numel()

    def cost_function(self) -> ca.Function:
        return ca.Function("cost", [self.theta, self.param], [self.cost])


def rollout_positions(dynamics, x0: ca.SX, theta: ca.SX, dt: float, steps: int) -> list[ca.SX]:
    """Euler rollout: the predicted positions (2,) at steps 0..K."""
    states = [x0]
    for _ in range(steps):
        states.append(euler_step_sx(dynamics.f_sx, states[-1], theta, dt))
    return [s[0:2] for s in states]


def _stage_indices(settings: OcpSettings) -> range:
    return range(0, settings.steps) if settings.quadrature == "left" else range(1, settings.steps + 1)


def _deviation(theta: ca.SX, settings: OcpSettings) -> ca.SX:
    """Horizon integral of eta1 (th1 - thd1)^2 + eta2 (th2 - thd2)^2 (theta is constant)."""
    horizon = settings.dt * settings.steps
    return horizon * (
        settings.eta1 * (theta[0] - settings.theta_d[0]) ** 2 + settings.eta2 * (theta[1] - settings.theta_d[1]) ** 2
    )


def _pair_repulsion(path_i: list[ca.SX], path_j: list[ca.SX], settings: OcpSettings) -> ca.SX:
    total = 0
    for k in _stage_indices(settings):
        d = path_i[k] - path_j[k]
        total += settings.dt * repulsion(ca.sumsqr(d), settings.avoidance)
    return settings.eta3 * total


def _obstacle_terms(paths: list[list[ca.SX]], known: ca.SX, centres: ca.SX, settings: OcpSettings
                    ) -> tuple[ca.SX, list[ca.SX]]:
    """The obstacles' cost of the robots whose predicted ``paths`` are given (robot s's row of
    ``known`` (S, O) says which it knows) and, in the constraint mode, their constraints."""
    terms, K = settings.obstacle_terms, settings.steps
    cost, constraints = 0, []
    for s, path in enumerate(paths):
        for o in range(terms.count):
            core = np.asarray(terms.vertices[o], dtype=float)
            flag = known[s, o]
            at = lambda k: centres[(o * (K + 1) + k) * 2 : (o * (K + 1) + k) * 2 + 2]  # noqa: E731
            if terms.mode == "cost":
                total = 0
                for k in _stage_indices(settings):
                    total += settings.dt * obstacle_penalty(core_distance_sx(path[k], core, at(k)), terms.radii[o],
                                                            settings.avoidance)
                cost += terms.eta * flag * total
            else:
                least = (settings.avoidance.radius + terms.radii[o] + terms.margin) ** 2
                constraints += [flag * (core_distance_sx(path[k], core, at(k)) - least) for k in range(1, K + 1)]
    return cost, constraints


def _obstacle_symbols(settings: OcpSettings, robots: int) -> tuple[ca.SX, ca.SX]:
    """The obstacle parameters: centres (O (K+1) 2,) and known (robots, O)."""
    count = settings.obstacle_count
    return ca.SX.sym("centres", count * (settings.steps + 1) * 2), ca.SX.sym("known", robots, count)


def _bounds(n_robots: int, theta_max: float) -> tuple[np.ndarray, np.ndarray]:
    return -theta_max * np.ones(2 * n_robots), theta_max * np.ones(2 * n_robots)


def build_local_problem(dynamics, settings: OcpSettings, n_neighbours: int) -> ParametricProblem:
    """Robot i's augmented local problem (4.9) with n neighbours (slot 0 = i)."""
    m, d = n_neighbours + 1, dynamics.state_dim
    theta = ca.SX.sym("theta", 2 * m)
    x0 = ca.SX.sym("x0", d * m)
    y = ca.SX.sym("y", 2 * m)
    z = ca.SX.sym("z", 2 * m)
    thetas = [theta[2 * s : 2 * s + 2] for s in range(m)]
    paths = [rollout_positions(dynamics, x0[d * s : d * s + d], thetas[s], settings.dt, settings.steps) for s in range(m)]
    cost = _deviation(thetas[0], settings)
    for s in range(1, m):
        cost += _pair_repulsion(paths[0], paths[s], settings)
    residual = theta - z
    cost += ca.dot(y, residual) + settings.rho / 2 * ca.sumsqr(residual)
    lb, ub = _bounds(m, settings.theta_max)
    param, constraints = ca.vertcat(x0, y, z), None
    if settings.obstacle_count:
        centres, known = _obstacle_symbols(settings, 1)
        extra, g = _obstacle_terms(paths[:1], known, centres, settings)
        cost += extra
        param, constraints = ca.vertcat(param, centres, ca.vec(known)), (ca.vertcat(*g) if g else None)
    return ParametricProblem("local", n_neighbours, settings, theta, param, cost, lb, ub, dynamics, constraints)


def pair_index(n_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of each unordered pair i < j, in the order of the central mask."""
    return np.triu_indices(n_robots, k=1)


def pair_mask(n_robots: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """The central problem's mask parameter (N(N-1)/2,) with 1 at the given pairs (rows < cols)."""
    mask = np.zeros(n_robots * (n_robots - 1) // 2)
    rows, cols = np.asarray(rows, dtype=int), np.asarray(cols, dtype=int)
    mask[rows * n_robots - rows * (rows + 1) // 2 + (cols - rows - 1)] = 1.0  # row-major triu order
    return mask


def build_central_problem(dynamics, settings: OcpSettings, n_robots: int) -> ParametricProblem:
    """The global problem (5.8): sum over robots of the theta deviation plus, for each
    neighbour pair, the repulsion counted once from each side (j in Theta_i and i in Theta_j).
    """
    d = dynamics.state_dim
    theta = ca.SX.sym("theta", 2 * n_robots)
    x0 = ca.SX.sym("x0", d * n_robots)
    rows, cols = pair_index(n_robots)
    mask = ca.SX.sym("mask", len(rows))
    thetas = [theta[2 * i : 2 * i + 2] for i in range(n_robots)]
    paths = [rollout_positions(dynamics, x0[d * i : d * i + d], thetas[i], settings.dt, settings.steps) for i in range(n_robots)]
    cost = 0
    for i in range(n_robots):
        cost += _deviation(thetas[i], settings)
    for p, (i, j) in enumerate(zip(rows, cols)):
        cost += 2 * mask[p] * _pair_repulsion(paths[i], paths[j], settings)
    lb, ub = _bounds(n_robots, settings.theta_max)
    param, constraints = ca.vertcat(x0, mask), None
    if settings.obstacle_count:
        centres, known = _obstacle_symbols(settings, n_robots)
        extra, g = _obstacle_terms(paths, known, centres, settings)
        cost += extra
        # known (N, O) row-major, as the fast backend reads it
        param, constraints = ca.vertcat(param, centres, ca.vec(known.T)), (ca.vertcat(*g) if g else None)
    return ParametricProblem("central", n_robots, settings, theta, param, cost, lb, ub, dynamics, constraints)
