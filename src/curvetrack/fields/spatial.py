"""The 3-D convergence-circulation field (3.5)-(3.7) and its saturation (3.15).

    u_i = -mu_i f_a2(grad(alpha1^2)) - lambda_i f_a1(grad(alpha2^2)) + varrho_i grad a1 x grad a2 + iota_i p

Every function works on arrays with a leading robots axis (N, ...), no loop over robots.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from curvetrack.curves.spatial import Curve3D, SurfaceValues

__all__ = ["FieldTerms", "competitive_projection", "feedforward", "field_terms", "combine", "saturate"]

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


def competitive_projection(q: np.ndarray, other: np.ndarray) -> np.ndarray:
    """f (3.6): ``q`` if ``other . q >= 0``, else ``q`` projected onto the null space of ``other^T``.

    ``q`` and ``other`` are (N, 3); ``other`` is the gradient of the other squared surface.
    """
    dot = np.einsum("ij,ij->i", other, q)
    norm2 = np.einsum("ij,ij->i", other, other)
    competing = (dot < 0) & (norm2 > 0)
    scale = np.where(competing, dot / np.where(norm2 > 0, norm2, 1.0), 0.0)
    return q - scale[:, None] * other


def feedforward(gradient: np.ndarray, dalpha_dt: np.ndarray) -> np.ndarray:
    """p = -M^-1 a (3.7) with M = [grad a1; grad a2; grad a1 x grad a2], a = [da1/dt; da2/dt; 0].

    The last row of M p = -a makes p orthogonal to c = grad a1 x grad a2, so p = A g1 + B g2
    with the 2x2 Gram system [g_k . g_l] (A, B) = -a: closed form, batched, and zero where
    det M = |c|^2 vanishes (singular points).
    """
    g1, g2 = gradient[:, 0, :], gradient[:, 1, :]
    g11 = np.einsum("ij,ij->i", g1, g1)
    g12 = np.einsum("ij,ij->i", g1, g2)
    g22 = np.einsum("ij,ij->i", g2, g2)
    det = g11 * g22 - g12**2  # = |g1 x g2|^2 = det M
    regular = det > SINGULAR_TOLERANCE * np.maximum(g11 * g22, 1.0)
    safe = np.where(regular, det, 1.0)
    a1, a2 = dalpha_dt[:, 0], dalpha_dt[:, 1]
    coef1 = -(g22 * a1 - g12 * a2) / safe
    coef2 = -(g11 * a2 - g12 * a1) / safe
    p = coef1[:, None] * g1 + coef2[:, None] * g2
    return np.where(regular[:, None], p, 0.0)


def field_terms(curve: Curve3D, positions: np.ndarray, t: float) -> FieldTerms:
    """The unmodulated terms of (3.5) at ``positions`` (N, 3), time ``t`` [s]."""
    surfaces = curve.evaluate(positions, t)
    alpha, gradient = surfaces.alpha, surfaces.gradient
    grad_sq1 = 2.0 * alpha[:, 0, None] * gradient[:, 0, :]  # grad(alpha1^2)
    grad_sq2 = 2.0 * alpha[:, 1, None] * gradient[:, 1, :]
    return FieldTerms(
        convergence1=-competitive_projection(grad_sq1, grad_sq2),
        convergence2=-competitive_projection(grad_sq2, grad_sq1),
        circulation=np.cross(gradient[:, 0, :], gradient[:, 1, :]),
        feedforward=feedforward(gradient, surfaces.dalpha_dt),
        surfaces=surfaces,
    )


def combine(terms: FieldTerms, mu, lam, varrho, iota) -> np.ndarray:
    """u (3.5) from the terms and the modulation functions (each scalar or (N,))."""
    def column(value):
        return np.broadcast_to(np.asarray(value, dtype=float), terms.circulation.shape[:1])[:, None]

    return (
        column(mu) * terms.convergence1
        + column(lam) * terms.convergence2
        + column(varrho) * terms.circulation
        + column(iota) * terms.feedforward
    )


def saturate(u: np.ndarray, v_max: float) -> np.ndarray:
    """(3.15): scale each row of ``u`` (N, 3) down to norm ``v_max`` when it is longer."""
    norm = np.linalg.norm(u, axis=-1, keepdims=True)
    return np.where(norm > v_max, u * (v_max / np.where(norm > 0, norm, 1.0)), u)
