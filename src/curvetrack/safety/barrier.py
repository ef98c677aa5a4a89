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
  has relative degree two. ``"stopping"`` (the default) below. ``"braking"`` (the paper's): h = sqrt(4 a_max (|dp| - D))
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
- ``"stopping"``: as between robots below, with the obstacle's motion known (it does not brake):
  h = s - D - eps - S(|w|), eps = (1/8 + sqrt(dim) / 2) a_max tau^2, the row ``a = g, b = n . w +
  gamma h + g . a_o`` with g = w / a_max + tau w / (2 |w|); inside (h < 0) ``a = -n, b = 2 n . w /
  tau - n . a_o``; :func:`obstacle_step` scales towards braking as :func:`barrier_step` does, since the
  distance to a convex body is convex (s(p + d) >= s(p) + n . d).

``"stopping"`` (double integrators, sampled-data; docs/explanation/safety.md, "A barrier that is
feasible in a crowd"): with the command held for a sub-step tau and S(s) = s^2 / (2 a_max) + s tau / 2
the distance a robot at speed s needs to stop by braking one sub-step at a time (at a_max, and the
last step at |v| / tau), h = |dp| - D - eps - S(|v_i|) - S(|v_j|), eps = (1/4 + sqrt(dim)) a_max tau^2
the room a sub-step needs between its samples. Robot i's own part of the change of h over a
sub-step under the held u is bounded (|dp(tau)| >= e . dp(tau), e = dp / |dp|) by

    Phi_i(u) = S(|v_i + u tau|) - S(|v_i|) - tau e . v_i - tau^2 / 2 e . u,     h(tau) >= h - Phi_i - Phi_j,

and braking b_i = -v_i min(a_max, |v_i| / tau) / |v_i| has Phi_i(b_i) <= 0 (exactly). So with
h >= 0 each robot keeps Phi_i <= w_i gamma tau h, w_i = |v_i| / (|v_i| + |v_j|) its share, and h
stays >= 0 at every sample; between them |dp| >= D. The QP row is its first-order form (the
derivative of S along u, which braking meets): ``a = v_i / a_max + tau v_i / (2 |v_i|), b = e . v_i
+ w_i gamma h``; then :func:`barrier_step` gives the largest lambda in [0, 1] for which b_i +
lambda (u_i - b_i) keeps Phi_i <= w_i gamma tau h exactly, and the filter applies it. Where h < 0
(already inside: noise, a start, a robot that did not brake) the rows ask only that i's own motion
does not bring it closer: ``a = -e, b = 2 e . v_i / tau`` (e . v_i gamma if tau = 0), and lambda
keeps e . (its displacement) >= 0 (or braking's, if that is less). Braking is always feasible.
"""

from __future__ import annotations

from typing import Literal, Optional

import casadi as ca

from curvetrack.params import Int, NonNegativeFloat, Params, PositiveFloat

__all__ = ["SafetySettings", "Barrier", "barrier_row", "barrier_step", "neighbour_pairs", "obstacle_rows", "obstacle_step", "step_limit",
           "stopping_brake", "stopping_distance", "sampling_room"]

Barrier = Literal["braking", "second-order", "stopping"]
GAP_FLOOR = 1e-9  # m: |dp| - D is kept above this inside the braking barrier's square root
SPEED_FLOOR = 1e-9  # m/s: the stopping barrier's shares are even when both robots stand still


class SafetySettings(Params):
    """``[safety]``: ``filter`` ``"none"`` or ``"cbf"`` (decentralized safety barrier
    certificates); ``margin`` [m] added to r_i + r_j (the allowance for localisation noise);
    ``gamma`` [1/s] the barrier's rate; ``max_speed`` [m/s] (single integrators) and
    ``max_acceleration`` [m/s^2] (double integrators), the box on each component of the command
    (defaults from the dynamics: :func:`curvetrack.safety.filter.default_bounds`); ``barrier``
    for double integrators (``"stopping"``, the default: feasible by construction in a crowd and
    exact between the sub-steps, module docstring; ``"braking"``, the paper's; ``"second-order"``); ``neighbours``:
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
    barrier: Barrier = "stopping"
    neighbours: Int(ge=1, le=100) = 16
    solver: Literal["exact", "proxsuite"] = "exact"
    measurement: Literal["cycle", "substep"] = "cycle"
    time_horizon: PositiveFloat = 2.0  # s, ORCA's: collisions avoided within this time of the velocities
    sensing_range: Optional[PositiveFloat] = None  # m: the filter's neighbours; None: robots.range

    def reach(self, comm_range: float) -> float:
        """The distance within which the filter sees neighbours: ``sensing_range``, else ``comm_range``."""
        return float(self.sensing_range) if self.sensing_range is not None else float(comm_range)

    @property
    def active(self) -> bool:
        return self.filter != "none"


def sampling_room(dim: int, a_max: float, tau: float) -> float:
    """eps of the "stopping" barrier between two robots (module docstring): what a sub-step of tau
    at accelerations up to a_max per component may dip between its samples."""
    return (0.25 + dim**0.5) * a_max * tau**2


def stopping_distance(speed, a_max: float, tau: float):
    """S(s): the distance to stop from ``speed`` braking a sub-step tau at a time (module docstring)."""
    return speed**2 / (2 * a_max) + speed * tau / 2


def _stopping_gap(dp, vi, vj, prm, dim: int):
    """The "stopping" barrier's pieces (module docstring): h, e = dp / |dp|, S and robot i's share."""
    distance, a_max, tau = prm[0], prm[2], prm[3]
    d = ca.sqrt(ca.sumsqr(dp))
    si, sj = ca.sqrt(ca.sumsqr(vi)), ca.sqrt(ca.sumsqr(vj))

    def stop(s):
        return stopping_distance(s, a_max, tau)

    h = d - distance - sampling_room(dim, a_max, tau) - stop(si) - stop(sj)
    share = (si + SPEED_FLOOR) / (si + sj + 2 * SPEED_FLOOR)  # i's share: its part of the braking
    return h, dp / d, si, stop, share


def stopping_brake(v, a_max, tau):
    """Braking along one's velocity v (CasADi or NumPy rows (N, dim)): at a_max, and at |v| / tau
    where that stops the robot within the sub-step tau (tau = 0: always at a_max)."""
    if isinstance(v, (ca.SX, ca.MX, ca.DM)):
        speed = ca.sqrt(ca.sumsqr(v))
        rate = ca.if_else(tau > 0, ca.fmin(a_max, speed / ca.fmax(tau, 1e-300)), a_max)
        return ca.if_else(speed > 0, -v * rate / ca.fmax(speed, 1e-300), ca.DM.zeros(v.shape))
    import numpy as np

    speed = np.linalg.norm(v, axis=-1, keepdims=True)
    rate = np.minimum(a_max, speed / tau) if tau and tau > 0 else np.full_like(speed, a_max)
    return -np.divide(v * rate, speed, out=np.zeros_like(v), where=speed > 0)


def barrier_row(dim: int, command: Literal["velocity", "acceleration"], barrier: Barrier = "braking") -> ca.Function:
    """Robot i's share of one pair's constraint, ``barrier_row(dp (dim), dv (dim), vi (dim), prm
    (4)) -> (a (dim), b)`` with dv = v_i - v_j, vi robot i's own velocity (the "stopping" barrier
    needs each robot's speed) and prm = [D, gamma, a_max, tau] (tau: the sub-step the command is
    held, 0 if unknown), a . u_i <= b (module docstring)."""
    dp, dv, vi, prm = ca.SX.sym("dp", dim), ca.SX.sym("dv", dim), ca.SX.sym("vi", dim), ca.SX.sym("prm", 4)
    distance, gamma, a_max, tau = prm[0], prm[1], prm[2], prm[3]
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
        h, e, si, _, share = _stopping_gap(dp, vi, vi - dv, prm, dim)
        heading = ca.if_else(si > 0, vi / ca.fmax(si, 1e-300), ca.DM.zeros(dim))
        own = ca.dot(e, vi)  # i's own speed away from j
        inside = ca.if_else(tau > 0, 2 * own / ca.fmax(tau, 1e-300), gamma * own)
        a = ca.if_else(h >= 0, vi / a_max + tau * heading / 2, -e)
        b = ca.if_else(h >= 0, own + share * gamma * h, inside)
    else:
        raise ValueError(f"unknown barrier {barrier!r}")
    return ca.Function("barrier_row", [dp, dv, vi, prm], [a, b])


def step_limit(phi0, linear, quadratic, allowed):
    """The largest lambda in [0, 1] with phi0 + lambda linear + lambda^2 quadratic <= allowed
    (quadratic >= 0; 0 if even lambda = 0 exceeds it). CasADi or NumPy."""
    numeric = not isinstance(phi0, (ca.SX, ca.MX, ca.DM))
    if numeric:
        import numpy as np

        sqrt, where, fmax, fmin = np.sqrt, np.where, np.maximum, np.minimum
    else:
        sqrt, where, fmax, fmin = ca.sqrt, ca.if_else, ca.fmax, ca.fmin
    room = allowed - phi0
    root = sqrt(fmax(linear**2 + 4 * quadratic * fmax(room, 0.0), 0.0))
    # the positive root of quadratic l^2 + linear l = room, in the form that is exact where quadratic -> 0
    grows = where(linear > 0, 2 * room / fmax(linear + root, 1e-300), (root - linear) / fmax(2 * quadratic, 1e-300))
    flat = (linear <= 0) * (quadratic <= 0) if numeric else ca.logic_and(linear <= 0, quadratic <= 0)
    limit = where(flat, 1.0, fmin(grows, 1.0))
    return where(room < 0, 0.0, fmax(limit, 0.0))


def _sampled_limit(h, e, w, push, delta, allowed, a_max, tau):
    """The largest lambda in [0, 1] for which a robot's command brake + lambda delta, held tau,
    keeps its own part of a barrier's condition (module docstring), written once for CasADi (a
    pair, :func:`barrier_step`) and NumPy (obstacles, :func:`obstacle_step`, rows (..., dim)): e the
    direction away from the other, w the robot's velocity (relative to an obstacle's), push its
    braking acceleration (relative), ``allowed`` its share of gamma tau h. With h >= 0,
    Phi(brake + l delta) <= phi0 + l L + l^2 Q (|w0 + l tau delta| <= |w0| + l tau |delta|); with h
    < 0 its own displacement along e is kept at least 0 (or braking's)."""
    symbolic = isinstance(h, (ca.SX, ca.MX, ca.DM))
    if symbolic:
        dot, norm, fmax, where = ca.dot, lambda x: ca.sqrt(ca.sumsqr(x)), ca.fmax, ca.if_else
    else:
        import numpy as np

        dot, norm, fmax, where = (lambda x, y: np.sum(x * y, axis=-1)), (lambda x: np.linalg.norm(x, axis=-1)), \
            np.maximum, np.where

    def stop(s):
        return stopping_distance(s, a_max, tau)

    w0 = w + push * tau  # the velocity braking leaves at the end of the sub-step
    size = norm(delta)
    phi0 = stop(norm(w0)) - stop(norm(w)) - tau * dot(e, w) - tau**2 / 2 * dot(e, push)
    linear = tau * dot(w0, delta) / a_max + tau**2 / 2 * (size - dot(e, delta))
    kept = step_limit(phi0, linear, tau**2 * size**2 / (2 * a_max), allowed)
    moved = tau * dot(e, w) + tau**2 / 2 * dot(e, push)
    away = step_limit(-moved, -tau**2 / 2 * dot(e, delta), 0.0 * moved, fmax(-moved, 0.0))
    return where(h >= 0, kept, away)


def barrier_step(dim: int, command: Literal["velocity", "acceleration"], barrier: Barrier = "braking") -> ca.Function:
    """The sampled-data step of the "stopping" barrier (module docstring): ``barrier_step(dp, dv,
    vi, ui, prm) -> (lambda, brake)``, the largest lambda in [0, 1] for which robot i's command b_i + lambda
    (u_i - b_i), b_i its braking, held for tau = prm[3], keeps its part of the pair's condition
    exactly, and b_i (dim). lambda = 1 for the other barriers and for tau = 0 (nothing to scale)."""
    dp, dv, vi, ui = (ca.SX.sym(name, dim) for name in ("dp", "dv", "vi", "ui"))
    prm = ca.SX.sym("prm", 4)
    if command == "velocity" or barrier != "stopping":
        return ca.Function("barrier_step", [dp, dv, vi, ui, prm], [ca.DM(1.0), ca.DM.zeros(dim)])
    gamma, a_max, tau = prm[1], prm[2], prm[3]
    h, e, _, _, share = _stopping_gap(dp, vi, vi - dv, prm, dim)
    brake = stopping_brake(vi, a_max, tau)
    limit = ca.if_else(tau > 0, _sampled_limit(h, e, vi, brake, ui - brake, share * gamma * tau * h, a_max, tau), 1.0)
    return ca.Function("barrier_step", [dp, dv, vi, ui, prm], [limit, brake])


def obstacle_rows(signed, normal, relative, obstacle_acceleration, command: Literal["velocity", "acceleration"],
                  barrier: Barrier, distance: float, gamma: float, a_max: float, tau: float = 0.0):
    """The obstacles' constraints a . u_i <= b on N robots' commands (module docstring):
    ``signed`` (N, O) centre-to-surface distances, ``normal`` (N, O, dim), ``relative`` (N, O, dim)
    the velocity relative to the obstacle's (velocity commands: the obstacle's velocity itself),
    ``obstacle_acceleration`` (O, dim); ``distance`` = r + margin; ``tau`` the sub-step the
    command is held (the "stopping" barrier). Returns a (N, O, dim), b (N, O)."""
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
        h, speed = _obstacle_gap(signed, relative, distance, a_max, tau, normal.shape[-1])
        heading = np.divide(relative, speed[..., None], out=np.zeros_like(relative), where=speed[..., None] > 0)
        gradient = relative / a_max + tau * heading / 2  # of S(|w|) along the relative acceleration
        towards = np.einsum("nok,ok->no", gradient, obstacle_acceleration)
        outside = h >= 0
        inside_b = (2 * closing / tau if tau > 0 else gamma * closing) - pushed
        return (np.where(outside[..., None], gradient, a),
                np.where(outside, closing + gamma * h + towards, inside_b))
    return a, 2 * gamma * closing + gamma**2 * (signed - distance) - pushed


def _obstacle_gap(signed, relative, distance, a_max, tau, dim):
    """The "stopping" barrier of an obstacle (one robot brakes): h = s - D - eps - S(|w|), and |w|."""
    import numpy as np

    speed = np.linalg.norm(relative, axis=-1)
    room = sampling_room(dim, a_max, tau) / 2  # one robot's part
    return signed - distance - room - stopping_distance(speed, a_max, tau), speed


def obstacle_step(signed, normal, relative, obstacle_acceleration, velocity, command, distance: float, gamma: float,
                  a_max: float, tau: float):
    """The "stopping" barrier's sampled-data step for the obstacles (module docstring, one robot
    takes the whole condition): for N robots with ``velocity`` (N, dim) and filtered ``command``
    (N, dim), the largest lambda (N, O) in [0, 1] for which brake + lambda (command - brake)
    keeps each obstacle's condition over the sub-step tau (exact for static convex obstacles;
    ``relative`` the velocity relative to the obstacle's, ``obstacle_acceleration`` (O, dim))."""
    import numpy as np

    h, _ = _obstacle_gap(signed, relative, distance, a_max, tau, normal.shape[-1])
    brake = stopping_brake(velocity, a_max, tau)[:, None, :]
    return _sampled_limit(h, normal, relative, brake - obstacle_acceleration[None], command[:, None, :] - brake,
                          gamma * tau * np.maximum(h, 0.0), a_max, tau)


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
