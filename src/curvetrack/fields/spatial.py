"""The 3-D convergence-circulation field (3.5)-(3.7) and its saturation (3.15).

    u_i = -mu_i f_a2(grad(alpha1^2)) - lambda_i f_a1(grad(alpha2^2)) + varrho_i grad a1 x grad a2 + iota_i p

Every formula is written once, on components (:mod:`curvetrack.fields.ops`): evaluated on
arrays with a leading robots axis (N, ...), no loop over robots, by the functions of arrays here
(``competitive_projection``, ``feedforward``, ``field_terms``, ``combine``, ``saturate``), or as
CasADi expressions compiled for the cascade's loop (:mod:`curvetrack.fields.compiled`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from curvetrack.curves.spatial import Curve3D, SurfaceValues
from curvetrack.fields.ops import NUMERIC, Ops, columns, cross, dot, norm, stacked

__all__ = ["FieldTerms", "competitive_projection", "feedforward", "field_terms", "combine", "saturate", "projection",
           "feedforward_of", "terms_of", "combined", "saturated"]

# Below this |grad a1 x grad a2|^2 the matrix M of Definition 3.2 is treated as singular (a
# singular point of alpha1, Remark 3.1) and the feedforward term is set to zero there.
SINGULAR_TOLERANCE = 1e-12


class FieldTerms(NamedTuple):
    """The four unmodulated terms of (3.5) at N robots, each (N, 3), and the surface values."""

    convergence1: np.ndarray  # -f_a2(grad(alpha1^2))
    convergence2: np.ndarray  # -f_a1(grad(alpha2^2))
    circulation: np.ndarray  # grad a1 x grad a2
    feedforward: np.ndarray  # p = -M^-1 a (3.7)
    surfaces: SurfaceValues


def projection(q, other, ops: Ops = NUMERIC):
    """f (3.6) on components: ``q`` if ``other . q >= 0``, else ``q`` projected onto the null space
    of ``other^T`` (see :mod:`curvetrack.fields.ops`)."""
    along, norm2 = dot(other, q), dot(other, other)
    competing = ops.both(along < 0, norm2 > 0)
    scale = ops.where(competing, along / ops.where(norm2 > 0, norm2, 1.0), 0.0)
    return tuple(qk - scale * ok for qk, ok in zip(q, other))


def competitive_projection(q: np.ndarray, other: np.ndarray) -> np.ndarray:
    """f (3.6) at N robots: ``q`` and ``other`` (N, 3); ``other`` is the gradient of the other
    squared surface."""
    return stacked(projection(columns(q), columns(other)))


def feedforward_of(g1, g2, a1, a2, ops: Ops = NUMERIC):
    """p = -M^-1 a (3.7) on components, with M = [grad a1; grad a2; grad a1 x grad a2] and
    a = [da1/dt; da2/dt; 0].

    The last row of M p = -a makes p orthogonal to c = grad a1 x grad a2, so p = A g1 + B g2
    with the 2x2 Gram system [g_k . g_l] (A, B) = -a: closed form, and zero where det M = |c|^2
    vanishes (singular points)."""
    g11, g12, g22 = dot(g1, g1), dot(g1, g2), dot(g2, g2)
    det = g11 * g22 - g12 * g12  # = |g1 x g2|^2 = det M
    regular = det > SINGULAR_TOLERANCE * ops.fmax(g11 * g22, 1.0)
    safe = ops.where(regular, det, 1.0)
    coef1 = -(g22 * a1 - g12 * a2) / safe
    coef2 = -(g11 * a2 - g12 * a1) / safe
    return tuple(ops.where(regular, coef1 * x1 + coef2 * x2, 0.0) for x1, x2 in zip(g1, g2))


def feedforward(gradient: np.ndarray, dalpha_dt: np.ndarray) -> np.ndarray:
    """p (3.7) at N robots from the gradients (N, 2, 3) and the time derivatives (N, 2)."""
    return stacked(feedforward_of(columns(gradient[:, 0, :]), columns(gradient[:, 1, :]), dalpha_dt[:, 0],
                                  dalpha_dt[:, 1]))


def terms_of(alpha1, alpha2, g1, g2, a1, a2, ops: Ops = NUMERIC) -> tuple:
    """The four unmodulated terms of (3.5) on components, from the surface values: alpha_k,
    grad alpha_k (g1, g2) and d alpha_k / dt (a1, a2)."""
    grad_sq1 = tuple(2.0 * alpha1 * g for g in g1)  # grad(alpha1^2)
    grad_sq2 = tuple(2.0 * alpha2 * g for g in g2)
    return (tuple(-v for v in projection(grad_sq1, grad_sq2, ops)), tuple(-v for v in projection(grad_sq2, grad_sq1, ops)),
            cross(g1, g2), feedforward_of(g1, g2, a1, a2, ops))


def field_terms(curve: Curve3D, positions: np.ndarray, t: float) -> FieldTerms:
    """The unmodulated terms of (3.5) at ``positions`` (N, 3), time ``t`` [s]."""
    surfaces = curve.evaluate(positions, t)
    alpha, gradient, rate = surfaces.alpha, surfaces.gradient, surfaces.dalpha_dt
    terms = terms_of(alpha[:, 0], alpha[:, 1], columns(gradient[:, 0, :]), columns(gradient[:, 1, :]), rate[:, 0],
                     rate[:, 1])
    return FieldTerms(*(stacked(term) for term in terms), surfaces=surfaces)


def combined(terms, mu, lam, varrho, iota) -> tuple:
    """u (3.5) on components from the terms (conv1, conv2, circulation, feedforward)."""
    c1, c2, circulation, p = terms
    return tuple(((mu * a + lam * b) + varrho * c) + iota * d for a, b, c, d in zip(c1, c2, circulation, p))


def combine(terms: FieldTerms, mu, lam, varrho, iota) -> np.ndarray:
    """u (3.5) from the terms and the modulation functions (each scalar or (N,))."""
    n = terms.circulation.shape[0]
    factors = [np.broadcast_to(np.asarray(value, dtype=float), (n,)) for value in (mu, lam, varrho, iota)]
    return stacked(combined([columns(term) for term in terms[:4]], *factors))


def saturated(u, v_max, ops: Ops = NUMERIC) -> tuple:
    """(3.15) on components: ``u`` scaled down to norm ``v_max`` when it is longer (a row within
    v_max is multiplied by 1, which keeps it to the bit)."""
    length = norm(u, ops)
    factor = ops.where(length > v_max, v_max / ops.where(length > 0, length, 1.0), 1.0)
    return tuple(uk * factor for uk in u)


def saturate(u: np.ndarray, v_max: float) -> np.ndarray:
    """(3.15): scale each row of ``u`` (N, 3) down to norm ``v_max`` when it is longer."""
    return stacked(saturated(columns(np.asarray(u, dtype=float)), v_max))
