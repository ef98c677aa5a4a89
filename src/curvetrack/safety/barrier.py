"""Decentralized safety barrier certificates (Wang, Ames & Egerstedt, IEEE T-RO 2017): the
constraint that one neighbour j puts on robot i's command, written once as a CasADi function
of the relative position and velocity (docs/explanation/safety.md).

Robots i and j, dp = p_i - p_j, dv = v_i - v_j, D = r_i + r_j + margin. Each pair's constraint
is shared between its two robots: robot i takes half, a . u_i <= b, and j the same with dp, dv
negated, so that the two halves add up to the pair's condition.

- Single integrators (the command is the velocity u_i): h = |dp|^2 - D^2, relative degree one.
  The pair's condition dh/dt >= -gamma h reads -2 dp . (u_i - u_j) <= gamma h; robot i's half is
  ``a = -2 dp, b = gamma h / 2``.
- Double integrators (the command is the acceleration u_i). The position barrier |dp|^2 - D^2
  has relative degree two. ``"braking"`` (the paper's, the default): h = sqrt(4 a_max (|dp| - D))
  + dp . dv / |dp|, the distance left after both robots brake at a_max, of relative degree one;
  dh/dt >= -gamma h reads
      -dp . (u_i - u_j) <= gamma h |dp| + |dv|^2 - (dp . dv)^2 / |dp|^2 + 2 a_max dp . dv / sqrt(4 a_max (|dp| - D)),
  so ``a = -dp`` and b half the right side. ``"second-order"``: the exponential barrier of the
  position barrier itself, h'' + 2 gamma h' + gamma^2 h >= 0 with h = |dp|^2 - D^2:
  ``a = -2 dp, b = (2 |dv|^2 + 4 gamma dp . dv + gamma^2 h) / 2``.

The paper's class-K function is gamma h^3; here it is gamma h, so that gamma is a rate [1/s]
in every case (a reading, docs/explanation/safety.md).

Obstacles (:func:`obstacle_rows`) do not cooperate: robot i takes the whole condition. With s
the signed distance of i's centre from the obstacle's surface, n its outward normal, D = r_i +
margin, w = v_i - v_o the velocity relative to the obstacle's, a_o its acceleration:

- velocity commands: h = s - D, dh/dt = n . (u_i - v_o) >= -gamma h:  ``a = -n, b = gamma h - n . v_o``;
- ``"braking"``: h = sqrt(2 a_max (s - D)) + n . w (only the robot brakes), dh/dt >= -gamma h with
  the term (dn/dt) . w >= 0 left out (it is >= 0 for a convex body: the distance is convex), so
  the constraint is sufficient: ``a = -n, b = gamma h + a_max n . w / sqrt(2 a_max (s - D)) - n . a_o``;
- ``"second-order"``: h = s - D, h'' + 2 gamma h' + gamma^2 h >= 0 with h'' >= n . (u_i - a_o):
  ``a = -n, b = 2 gamma n . w + gamma^2 h - n . a_o``.
"""

from __future__ import annotations

from typing import Literal, Optional

import casadi as ca

from curvetrack.params import Int, NonNegativeFloat, Params, PositiveFloat

__all__ = ["SafetySettings", "Barrier", "barrier_row", "neighbour_pairs", "obstacle_rows"]

Barrier = Literal["braking", "second-order"]
GAP_FLOOR = 1e-9  # m: |dp| - D is kept above this inside the braking barrier's square root


class SafetySettings(Params):
    """``[safety]``: ``filter`` ``"none"`` or ``"cbf"`` (decentralized safety barrier
    certificates); ``margin`` [m] added to r_i + r_j (the allowance for localisation noise);
    ``gamma`` [1/s] the barrier's rate; ``max_speed`` [m/s] (single integrators) and
    ``max_acceleration`` [m/s^2] (double integrators), the box on each component of the command
    (defaults from the dynamics: :func:`curvetrack.safety.filter.default_bounds`); ``barrier``
    for double integrators (``"braking"``, the paper's, or ``"second-order"``); ``neighbours``:
    constraints from at most this many nearest neighbours within range; ``solver``
    (``"exact"``: the compiled active-set solver, ``"proxsuite"``: the reference QP solver);
    ``measurement``: the positions the filter sees at each sub-step, ``"cycle"`` (the true
    motion plus the cycle's localisation error, held) or ``"substep"`` (a fresh error at each
    sub-step). ``filter = "orca"`` is ORCA instead (:mod:`curvetrack.safety.orca`: planar
    velocities only), with its ``time_horizon`` [s] and the same margin, neighbours and speed
    bound."""

    filter: Literal["none", "cbf", "orca"] = "none"
    margin: NonNegativeFloat = 0.05
    gamma: PositiveFloat = 5.0
    max_speed: Optional[PositiveFloat] = None
    max_acceleration: Optional[PositiveFloat] = None
    barrier: Barrier = "braking"
    neighbours: Int(ge=1, le=100) = 16
    solver: Literal["exact", "proxsuite"] = "exact"
    measurement: Literal["cycle", "substep"] = "cycle"
    time_horizon: PositiveFloat = 2.0  # s, ORCA's: collisions avoided within this time of the velocities

    @property
    def active(self) -> bool:
        return self.filter != "none"


def barrier_row(dim: int, command: Literal["velocity", "acceleration"], barrier: Barrier = "braking") -> ca.Function:
    """Robot i's half of one pair's constraint, ``barrier_row(dp (dim), dv (dim), prm (3)) ->
    (a (dim), b)`` with prm = [D, gamma, a_max], a . u_i <= b (module docstring)."""
    dp, dv, prm = ca.SX.sym("dp", dim), ca.SX.sym("dv", dim), ca.SX.sym("prm", 3)
    distance, gamma, a_max = prm[0], prm[1], prm[2]
    if command == "velocity":
        h = ca.sumsqr(dp) - distance**2
        a, b = -2 * dp, gamma * h / 2
    elif barrier == "braking":
        d = ca.sqrt(ca.sumsqr(dp))
        root = ca.sqrt(4 * a_max * ca.fmax(d - distance, GAP_FLOOR))
        closing = ca.dot(dp, dv)
        h = root + closing / d
        a = -dp
        b = (gamma * h * d + ca.sumsqr(dv) - closing**2 / d**2 + 2 * a_max * closing / root) / 2
    elif barrier == "second-order":
        h = ca.sumsqr(dp) - distance**2
        a = -2 * dp
        b = (2 * ca.sumsqr(dv) + 4 * gamma * ca.dot(dp, dv) + gamma**2 * h) / 2
    else:
        raise ValueError(f"unknown barrier {barrier!r}")
    return ca.Function("barrier_row", [dp, dv, prm], [a, b])


def obstacle_rows(signed, normal, relative, obstacle_acceleration, command: Literal["velocity", "acceleration"],
                  barrier: Barrier, distance: float, gamma: float, a_max: float):
    """The obstacles' constraints a . u_i <= b on N robots' commands (module docstring):
    ``signed`` (N, O) centre-to-surface distances, ``normal`` (N, O, dim), ``relative`` (N, O, dim)
    the velocity relative to the obstacle's (velocity commands: the obstacle's velocity itself),
    ``obstacle_acceleration`` (O, dim); ``distance`` = r + margin. Returns a (N, O, dim), b (N, O)."""
    import numpy as np

    a = -normal
    if command == "velocity":
        return a, gamma * (signed - distance) - np.einsum("nok,nok->no", normal, relative)
    closing = np.einsum("nok,nok->no", normal, relative)
    pushed = np.einsum("nok,ok->no", normal, obstacle_acceleration)
    if barrier == "braking":
        root = np.sqrt(2 * a_max * np.maximum(signed - distance, GAP_FLOOR))
        return a, gamma * (root + closing) + a_max * closing / root - pushed
    return a, 2 * gamma * closing + gamma**2 * (signed - distance) - pushed


def neighbour_pairs(positions, comm_range: float):
    """Unordered pairs (i < j) with |p_i - p_j| <= R, from a k-d tree (linear in N at fixed
    density): (rows, cols). The ADMM neighbour sets are built from the same pairs."""
    import numpy as np
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(comm_range, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    pairs = np.sort(pairs, axis=1)
    return pairs[:, 0], pairs[:, 1]
