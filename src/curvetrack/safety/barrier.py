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
  ``a = -n, b = 2 gamma n . w + gamma^2 h - n . a_o``;
- ``"stopping"``: h = s - D - |w|^2 / (2 a_max), dh/dt >= n . w - w . (u_i - a_o) / a_max:
  ``a = w / a_max, b = n . w + gamma h + w . a_o / a_max``.

``"stopping"`` (double integrators, between robots): h = |dp| - D - (|v_i|^2 + |v_j|^2) / (2 a_max),
the gap that is left if both robots brake along their own velocities at a_max now. Under that
braking d|dp|/dt >= -(|v_i| + |v_j|) and each speed term falls at |v|, so dh/dt >= 0: braking keeps
{h >= 0}. The pair's condition dh/dt >= -gamma h reads (v_i . u_i + v_j . u_j) / a_max <= d|dp|/dt +
gamma h; robot i takes the share w_i = |v_i| / (|v_i| + |v_j|) of the right side: ``a = v_i / a_max,
b = w_i (dp . dv / |dp| + gamma h)``. Braking (v_i . u_i <= -a_max |v_i|) satisfies every row at
once, since w_i d|dp|/dt >= -|v_i|: where every h >= 0 each robot's QP is feasible, inside its
box. Where a sub-step's overshoot left h < 0, the QP can be infeasible, and the fallback brakes.
"""

from __future__ import annotations

from typing import Literal, Optional

import casadi as ca

from curvetrack.params import Int, NonNegativeFloat, Params, PositiveFloat

__all__ = ["SafetySettings", "Barrier", "barrier_row", "neighbour_pairs", "obstacle_rows"]

Barrier = Literal["braking", "second-order", "stopping"]
GAP_FLOOR = 1e-9  # m: |dp| - D is kept above this inside the braking barrier's square root
SPEED_FLOOR = 1e-9  # m/s: the stopping barrier's shares are even when both robots stand still


class SafetySettings(Params):
    """``[safety]``: ``filter`` ``"none"`` or ``"cbf"`` (decentralized safety barrier
    certificates); ``margin`` [m] added to r_i + r_j (the allowance for localisation noise);
    ``gamma`` [1/s] the barrier's rate; ``max_speed`` [m/s] (single integrators) and
    ``max_acceleration`` [m/s^2] (double integrators), the box on each component of the command
    (defaults from the dynamics: :func:`curvetrack.safety.filter.default_bounds`); ``barrier``
    for double integrators (``"braking"``, the paper's, ``"second-order"``, or ``"stopping"``: feasible by
    construction in a crowd, module docstring); ``neighbours``:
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
    """Robot i's share of one pair's constraint, ``barrier_row(dp (dim), dv (dim), vi (dim), prm
    (3)) -> (a (dim), b)`` with dv = v_i - v_j, vi robot i's own velocity (the "stopping" barrier
    needs each robot's speed) and prm = [D, gamma, a_max], a . u_i <= b (module docstring)."""
    dp, dv, vi, prm = ca.SX.sym("dp", dim), ca.SX.sym("dv", dim), ca.SX.sym("vi", dim), ca.SX.sym("prm", 3)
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
    elif barrier == "stopping":
        d = ca.sqrt(ca.sumsqr(dp))
        vj = vi - dv
        si, sj = ca.sqrt(ca.sumsqr(vi)), ca.sqrt(ca.sumsqr(vj))
        h = d - distance - (ca.sumsqr(vi) + ca.sumsqr(vj)) / (2 * a_max)
        share = (si + SPEED_FLOOR) / (si + sj + 2 * SPEED_FLOOR)  # i's share: its part of the braking
        a = vi / a_max
        # where h < 0 (a sub-step's overshoot) the condition asks h back up; braking may not do that,
        # the QP is then infeasible and the fallback brakes. Asking only dh/dt >= 0 there kept every
        # QP feasible but let the overshoots add up: 10 of 60 crowd trials touched (docs/explanation/safety.md)
        b = share * (ca.dot(dp, dv) / d + gamma * h)
    else:
        raise ValueError(f"unknown barrier {barrier!r}")
    return ca.Function("barrier_row", [dp, dv, vi, prm], [a, b])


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
    if barrier == "stopping":
        speed2 = np.einsum("nok,nok->no", relative, relative)
        h = signed - distance - speed2 / (2 * a_max)
        towards = np.einsum("nok,ok->no", relative, obstacle_acceleration)
        return relative / a_max, closing + gamma * h + towards / a_max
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
