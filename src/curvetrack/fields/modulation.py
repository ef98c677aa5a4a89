"""Modulation functions and priority sets for collision avoidance (3.8)-(3.11), Defs. 3.3-3.7.

Each robot slows the components of its field in which it yields to a neighbour: convergence
to alpha1 = 0 (mu) and to alpha2 = 0 (lambda) yield to the neighbour closer to that surface,
circulation (varrho) to the neighbour ahead along grad a1 x grad a2; the emergency stop
(beta) halts both convergence terms and the feedforward near contact. Definition 3.7 is read
as docs/explanation/readings.md corrects it: robot i yields to j (j is in Xi^i) when |alpha_k(xi_i)| > |alpha_k(xi_j)|,
resp. Lambda_ij < Lambda_ji, ties going to the smaller index (j < i).

All work is over the (P,) arrays of directed neighbour pairs from a k-d tree; products over
each robot's pairs use ``np.multiply.at``; no Python loop over robots.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from pydantic import model_validator

from curvetrack.params import Params, PositiveFloat
from curvetrack.starts import pairs_within

__all__ = ["ModulationSettings", "Modulation", "directed_pairs", "collision_distance", "emergency_stop", "modulate"]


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


def collision_distance(distance: np.ndarray, settings: ModulationSettings) -> np.ndarray:
    """delta_ij (3.8)."""
    threshold = 2 * settings.augmented_radius + settings.epsilon
    value = (distance**2 - threshold**2) / (settings.range**2 - threshold**2)
    return np.where(distance >= threshold, value, 0.0)


def emergency_stop(distance: np.ndarray, settings: ModulationSettings) -> np.ndarray:
    """delta*_ij (3.9)."""
    contact = 2 * settings.augmented_radius
    threshold = contact + settings.epsilon
    ramp = (distance**2 - contact**2) / (threshold**2 - contact**2)
    return np.where(distance > threshold, 1.0, np.where(distance - contact >= 0, ramp, 0.0))


def _yields(measure_i: np.ndarray, measure_j: np.ndarray, i: np.ndarray, j: np.ndarray, greater: bool) -> np.ndarray:
    """Does i yield to j?  ``greater``: when measure_i > measure_j; else when measure_i < measure_j.
    Ties: the smaller index has priority."""
    strict = measure_i > measure_j if greater else measure_i < measure_j
    return np.where(measure_i != measure_j, strict, j < i)


def modulate(positions: np.ndarray, alpha: np.ndarray, tangent: np.ndarray, settings: ModulationSettings) -> Modulation:
    """The modulation functions of N robots.

    ``positions`` (N, 3), ``alpha`` (N, 2) = (alpha1, alpha2) at each robot, ``tangent`` (N, 3)
    = grad a1 x grad a2 at each robot (for the tangential priority (3.10)).
    """
    n = len(positions)
    i, j = directed_pairs(positions, settings.range)
    offset = positions[i] - positions[j]
    distance = np.linalg.norm(offset, axis=1)
    delta = np.abs(collision_distance(distance, settings))
    stop = np.abs(emergency_stop(distance, settings))
    lambda_ij = np.einsum("ij,ij->i", offset, tangent[i])  # (3.10), Lambda_ij
    lambda_ji = np.einsum("ij,ij->i", -offset, tangent[j])

    def product(mask: np.ndarray, values: np.ndarray) -> np.ndarray:
        out = np.ones(n)
        np.multiply.at(out, i[mask], values[mask])
        return out

    every = np.ones(len(i), dtype=bool)
    xi_mu = product(_yields(np.abs(alpha[i, 0]), np.abs(alpha[j, 0]), i, j, greater=True), delta)
    xi_lambda = product(_yields(np.abs(alpha[i, 1]), np.abs(alpha[j, 1]), i, j, greater=True), delta)
    xi_rho = product(_yields(lambda_ij, lambda_ji, i, j, greater=False), delta)
    beta = product(every, stop)
    return Modulation(
        mu=xi_mu * beta,
        lam=xi_lambda * beta,
        varrho=xi_rho,
        iota=beta,
        neighbours=np.bincount(i, minlength=n),
    )
