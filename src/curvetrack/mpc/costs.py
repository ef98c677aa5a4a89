"""Stage costs of the parameterized MPC (4.23), (4.29), (5.8)-(5.10).

Every function works on CasADi SX and on NumPy arrays alike (``ca.fmax`` / ``ca.exp`` accept
both), so the optimal-control problems and the metrics share one definition.
"""

from __future__ import annotations

from typing import Literal

import casadi as ca

from curvetrack.params import NonNegativeFloat, Params, PositiveFloat

__all__ = ["AvoidanceSettings", "RepulsionConstants", "repulsion", "exponential_repulsion", "set_repulsion",
           "ObstacleTerms", "obstacle_penalty", "ObstacleMode"]

Avoidance = Literal["exponential", "set"]
ObstacleMode = Literal["cost", "constraint"]
ExponentialForm = Literal["4.23", "5.9"]


def exponential_repulsion(d2, zeta: float, eps_e: float, form: ExponentialForm = "4.23"):
    """Scheme 1. (4.23): exp(-zeta (|d|^2 - eps_e)); (5.9) prints + eps_e instead.

    With eps_e = (2r)^2 the (4.23) form is 1 at contact distance 2r (docs/explanation/readings.md); the (5.9) form
    scales the whole term by exp(-2 zeta eps_e).
    """
    sign = -1.0 if form == "4.23" else 1.0
    return ca.exp(-zeta * (d2 + sign * eps_e))


def set_repulsion(d2, radius_sum: float, eps_s: float):
    """Scheme 2 (4.29)/(5.10): [(r_i + r_j + eps_s)^2 - |d|^2]_+^2 (C1, not C2)."""
    return ca.fmax((radius_sum + eps_s) ** 2 - d2, 0) ** 2


class RepulsionConstants(Params):
    """The repulsion's constants that do not depend on the robots (defaults: Sec. 5.2):
    ``zeta`` of (4.23), ``eps_s`` [m] of (4.29), and which printing of the exponential form."""

    zeta: PositiveFloat = 10.0
    eps_s: NonNegativeFloat = 0.2
    exponential_form: ExponentialForm = "4.23"


class AvoidanceSettings(RepulsionConstants):
    """Which collision-avoidance term and its constants: ``scheme``, ``eps_e`` [m^2] (4 r^2 for
    r = 0.3 m), the robots' ``radius`` r [m]."""

    scheme: Avoidance = "exponential"
    eps_e: PositiveFloat = 0.36
    radius: PositiveFloat = 0.3


def repulsion(d2, settings: AvoidanceSettings):
    """w(xi_i, xi_j) for squared distance d2, per the chosen scheme."""
    if settings.scheme == "exponential":
        return exponential_repulsion(d2, settings.zeta, settings.eps_e, settings.exponential_form)
    return set_repulsion(d2, 2 * settings.radius, settings.eps_s)


class ObstacleTerms(Params):
    """The obstacles in each robot's OCP (the dissertation's Sec. 6.2): their cores and growth
    radii (:mod:`curvetrack.obstacles.geometry`: a circle is a one-vertex core grown by its
    radius, a polygon its vertices), fixed for the run; where they are over the horizon and
    which robot knows which are the problem's parameters.

    ``mode = "cost"``: eta dt sum_k phi(D_k) added to the robot's stage cost, phi the avoidance
    scheme's form with the obstacle in place of the neighbour — (4.23)
    exp(-zeta (D - (r + R_o)^2)), 1 at contact, or (4.29) [(r + R_o + eps_s)^2 - D]_+^2 — where D
    is the squared distance from the robot's predicted centre to the core. ``"constraint"``:
    D_k >= (r + R_o + margin)^2 at every predicted step k = 1..K, a hard constraint (Ipopt's
    constraints; the fast backend's augmented Lagrangian)."""

    mode: ObstacleMode = "cost"
    eta: NonNegativeFloat = 50.0
    margin: NonNegativeFloat = 0.05
    vertices: tuple[tuple[tuple[float, float], ...], ...] = ()  # per obstacle, its core (V_o, 2) about its centre
    radii: tuple[float, ...] = ()  # per obstacle, R_o

    @property
    def count(self) -> int:
        return len(self.radii)


def obstacle_penalty(D, grown: float, avoidance: AvoidanceSettings):
    """phi(D) of one obstacle of growth radius ``grown`` (R_o) for the ``"cost"`` mode (the
    scheme of ``avoidance``, its constants and the robots' radius): see :class:`ObstacleTerms`."""
    reach = avoidance.radius + grown
    if avoidance.scheme == "exponential":
        return ca.exp(-avoidance.zeta * (D - reach**2))
    return ca.fmax((reach + avoidance.eps_s) ** 2 - D, 0) ** 2
