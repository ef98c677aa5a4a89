"""Modulation functions and priority sets for collision avoidance (3.8)-(3.11), Defs. 3.3-3.7.

Each robot slows the components of its field in which it yields to a neighbour: convergence
to alpha1 = 0 (mu) and to alpha2 = 0 (lambda) yield to the neighbour closer to that surface,
circulation (varrho) to the neighbour ahead along grad a1 x grad a2; the emergency stop
(beta) halts both convergence terms and the feedforward near contact. Definition 3.7 is read
as docs/explanation/readings.md corrects it: robot i yields to j (j is in Xi^i) when |alpha_k(xi_i)| > |alpha_k(xi_j)|,
resp. Lambda_ij < Lambda_ji, ties going to the smaller index (j < i).

What a pair contributes is written once, on components (:mod:`curvetrack.fields.ops`): over the
(P,) arrays of directed neighbour pairs from a k-d tree, with products over each robot's pairs
by ``np.multiply.at`` (no Python loop over robots), or compiled for the cascade's loop
(:mod:`curvetrack.fields.compiled`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydantic import model_validator

from curvetrack.fields.ops import NUMERIC, ROWS, Ops, columns, dot, norm
from curvetrack.params import Params, PositiveFloat
from curvetrack.starts import pairs_within

__all__ = ["ModulationSettings", "Modulation", "directed_pairs", "collision_distance", "emergency_stop", "modulate",
           "pair_factors", "modulated"]


class ModulationSettings(Params):
    """``augmented_radius`` r~ [m] (Def. 3.3), ``range`` R [m], safety ``epsilon`` [m] (3.8)."""

    augmented_radius: PositiveFloat = 0.6
    range: PositiveFloat = 1.4
    epsilon: PositiveFloat = 0.1

    @model_validator(mode="after")
    def _consistent(self):
        self.check_range()
        return self

    def check_range(self) -> None:
        if not self.range > 2 * self.augmented_radius + self.epsilon:
            raise ValueError(f"range: must exceed 2 augmented_radius + epsilon = "
                             f"{2 * self.augmented_radius + self.epsilon:g} m (the denominator of (3.8))")


class Modulation(NamedTuple):
    """mu, lambda, varrho, iota (3.11) and the neighbour count, each (N,)."""

    mu: np.ndarray
    lam: np.ndarray
    varrho: np.ndarray
    iota: np.ndarray
    neighbours: np.ndarray


def directed_pairs(positions: np.ndarray, comm_range: float) -> tuple[np.ndarray, np.ndarray]:
    """All ordered pairs (i, j), i != j, with |xi_i - xi_j| <= R (the sets Theta_i)."""
    pairs = pairs_within(positions, comm_range)
    if len(pairs) == 0:
        empty = np.empty(0, dtype=np.intp)
        return empty, empty
    return np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])


def collision_distance(distance, settings: ModulationSettings, ops: Ops = NUMERIC):
    """delta_ij (3.8) (``settings``: a ModulationSettings, or anything with its three values)."""
    threshold = 2 * settings.augmented_radius + settings.epsilon
    value = (distance * distance - threshold * threshold) / (settings.range * settings.range - threshold * threshold)
    return ops.where(distance >= threshold, value, 0.0)


def emergency_stop(distance, settings: ModulationSettings, ops: Ops = NUMERIC):
    """delta*_ij (3.9)."""
    contact = 2 * settings.augmented_radius
    threshold = contact + settings.epsilon
    ramp = (distance * distance - contact * contact) / (threshold * threshold - contact * contact)
    return ops.where(distance > threshold, 1.0, ops.where(distance - contact >= 0, ramp, 0.0))


def _yields(measure_i, measure_j, j_first, greater: bool, ops: Ops):
    """Does i yield to j?  ``greater``: when measure_i > measure_j; else when measure_i < measure_j.
    Ties: the smaller index has priority (``j_first``: j < i)."""
    strict = measure_i > measure_j if greater else measure_i < measure_j
    return ops.where(measure_i != measure_j, strict, j_first)


def pair_factors(p_i, p_j, alpha_i, alpha_j, tangent_i, tangent_j, j_first, settings, ops: Ops = NUMERIC) -> tuple:
    """What the pair (i, j), j in Theta_i, contributes to robot i's products (3.11), on components
    (:mod:`curvetrack.fields.ops`): the factors of xi_mu, xi_lambda, xi_varrho (delta_ij where i
    yields to j by Def. 3.7, else 1) and of beta (delta*_ij). ``p`` positions, ``alpha``
    (alpha1, alpha2), ``tangent`` grad a1 x grad a2 at each, ``j_first``: j < i."""
    offset = tuple(a - b for a, b in zip(p_i, p_j))
    distance = norm(offset, ops)
    delta = ops.fabs(collision_distance(distance, settings, ops))
    stop = ops.fabs(emergency_stop(distance, settings, ops))
    lambda_ij = dot(offset, tangent_i, ROWS)  # (3.10), Lambda_ij
    lambda_ji = dot(tuple(-o for o in offset), tangent_j, ROWS)
    rules = ((ops.fabs(alpha_i[0]), ops.fabs(alpha_j[0]), True), (ops.fabs(alpha_i[1]), ops.fabs(alpha_j[1]), True),
             (lambda_ij, lambda_ji, False))
    return tuple(ops.where(_yields(mi, mj, j_first, greater, ops), delta, 1.0) for mi, mj, greater in rules) + (stop,)


def modulated(xi) -> tuple:
    """mu, lambda, varrho, iota (3.11) from the products xi_mu, xi_lambda, xi_varrho, beta."""
    xi_mu, xi_lambda, xi_rho, beta = xi
    return xi_mu * beta, xi_lambda * beta, xi_rho, beta


def modulate(positions: np.ndarray, alpha: np.ndarray, tangent: np.ndarray, settings: ModulationSettings) -> Modulation:
    """The modulation functions of N robots.

    ``positions`` (N, 3), ``alpha`` (N, 2) = (alpha1, alpha2) at each robot, ``tangent`` (N, 3)
    = grad a1 x grad a2 at each robot (for the tangential priority (3.10)).
    """
    n = len(positions)
    i, j = directed_pairs(positions, settings.range)
    factors = pair_factors(columns(positions[i]), columns(positions[j]), (alpha[i, 0], alpha[i, 1]),
                           (alpha[j, 0], alpha[j, 1]), columns(tangent[i]), columns(tangent[j]), j < i, settings)
    products = np.ones((n, 4))
    np.multiply.at(products, i, np.column_stack(factors))  # each robot's pairs in their order
    mu, lam, varrho, iota = modulated(products.T)
    return Modulation(mu=mu, lam=lam, varrho=varrho, iota=iota, neighbours=np.bincount(i, minlength=n))
