"""Obstacles' geometry: where each body is at time t, how far a point is from it, and which way
is out — vectorised over points (a leading robots axis) and obstacles.

Every planar obstacle is one form, a convex **core** grown by a radius R: a circle is a
one-vertex core (its centre) grown by its radius, a convex polygon its vertices grown by 0. So
one function, :func:`core_distance`, serves the two shapes, here and in the MPC's costs (the
CasADi form, :func:`core_distance_sx`, and the fast backend's C driver, which implements the same
closest-point rule; the tests hold all three to each other). 3-D bodies (sphere, vertical
cylinder, axis-aligned box) have their exact signed distances in :func:`surface_distance`.

The signed distance of a point from a body's surface is negative inside it; a robot of radius r
touches an obstacle when its centre's signed distance is below r.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

__all__ = ["Body", "core_distance", "core_distance_sx", "surface_distance", "PLANAR", "SPATIAL"]

PLANAR = ("circle", "polygon")
SPATIAL = ("sphere", "cylinder", "box")


def core_distance(points: np.ndarray, vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Squared distance D (N,) from points (N, 2) to the convex core with ``vertices`` (V, 2)
    (counter-clockwise; V = 1 a point), its closest points q (N, 2), and whether each point is
    inside the core (N,) (D = 0 there; q is then the nearest point of its boundary)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if len(v) == 1:
        diff = p - v[0]
        return np.einsum("ij,ij->i", diff, diff), np.broadcast_to(v[0], p.shape).copy(), np.zeros(len(p), dtype=bool)
    a, b = v, np.roll(v, -1, axis=0)  # edges a -> b
    edge = b - a  # (V, 2)
    rel = p[:, None, :] - a[None]  # (N, V, 2)
    t = np.clip(np.einsum("nvk,vk->nv", rel, edge) / np.einsum("vk,vk->v", edge, edge), 0.0, 1.0)
    q = a[None] + t[..., None] * edge[None]  # (N, V, 2)
    d2 = np.sum((p[:, None, :] - q) ** 2, axis=-1)  # (N, V)
    best = np.argmin(d2, axis=1)
    rows = np.arange(len(p))
    cross = edge[None, :, 0] * rel[..., 1] - edge[None, :, 1] * rel[..., 0]  # > 0: left of the edge, inside
    inside = np.all(cross >= 0, axis=1)
    D = np.where(inside, 0.0, d2[rows, best])
    return D, q[rows, best], inside


def core_distance_sx(p: ca.SX, vertices: np.ndarray, offset: ca.SX) -> ca.SX:
    """D of :func:`core_distance` as CasADi: the squared distance from p (2,) to the core with
    ``vertices`` (V, 2, numbers) translated by ``offset`` (2,), 0 inside (the Ipopt problems)."""
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if len(v) == 1:
        return ca.sumsqr(p - offset - v[0])
    rel0 = p - offset
    nearest, outside = None, None
    for k in range(len(v)):
        a, b = v[k], v[(k + 1) % len(v)]
        edge = b - a
        rel = rel0 - a
        t = ca.fmin(ca.fmax((rel[0] * edge[0] + rel[1] * edge[1]) / float(edge @ edge), 0), 1)
        d2 = (rel[0] - t * edge[0]) ** 2 + (rel[1] - t * edge[1]) ** 2
        right = -(edge[0] * rel[1] - edge[1] * rel[0])  # > 0: outside this edge's line
        nearest = d2 if nearest is None else ca.fmin(nearest, d2)
        outside = right if outside is None else ca.fmax(outside, right)
    return ca.if_else(outside > 0, nearest, 0)


def _planar_surface(points: np.ndarray, vertices: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    D, q, inside = core_distance(points, vertices)
    diff = points - q
    gap = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(gap[:, None] > 0, diff / np.where(gap > 0, gap, 1.0)[:, None], [1.0, 0.0])
    normal = np.where(inside[:, None], -normal, normal)
    signed = np.where(inside, -gap, gap) - radius
    return signed, normal


def _box_surface(points: np.ndarray, half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance and outward normal of an axis-aligned box centred at 0 (any dimension)."""
    d = np.abs(points) - half
    sign = np.where(points >= 0, 1.0, -1.0)
    outside = np.maximum(d, 0.0)
    out_norm = np.linalg.norm(outside, axis=1)
    worst = np.argmax(d, axis=1)
    inner = d[np.arange(len(points)), worst]
    signed = np.where(out_norm > 0, out_norm, np.minimum(inner, 0.0))
    face = np.zeros_like(points)
    face[np.arange(len(points)), worst] = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(out_norm[:, None] > 0, outside / np.where(out_norm > 0, out_norm, 1.0)[:, None], face) * sign
    return signed, normal


def surface_distance(points: np.ndarray, body: "Body", centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (N,) of points (N, dim) from the surface of ``body`` with its centre at
    ``centre`` (dim,) (negative inside), and the outward unit normal there (N, dim): the
    direction in which the distance grows fastest (the gradient of the distance)."""
    p = np.asarray(points, dtype=float).reshape(-1, body.dim) - np.asarray(centre, dtype=float)
    if body.shape in PLANAR:
        return _planar_surface(p, body.vertices, body.radius)
    if body.shape == "sphere":
        return _planar_surface_nd(p, body.radius)
    if body.shape == "box":
        return _box_surface(p, body.half)
    # vertical cylinder: a 2-D box in (radial distance - R, height about the middle)
    radial = np.linalg.norm(p[:, :2], axis=1)
    local = np.stack([radial, p[:, 2]], axis=1)
    signed, n2 = _box_surface(local, np.array([body.radius, body.half[2]]))
    with np.errstate(invalid="ignore", divide="ignore"):
        across = np.where(radial[:, None] > 0, p[:, :2] / np.where(radial > 0, radial, 1.0)[:, None], [1.0, 0.0])
    normal = np.concatenate([across * n2[:, :1], n2[:, 1:]], axis=1)  # (radial, z) back to (x, y, z)
    return signed, normal


def _planar_surface_nd(p: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    gap = np.linalg.norm(p, axis=1)
    unit = np.zeros(p.shape[1])
    unit[0] = 1.0
    with np.errstate(invalid="ignore", divide="ignore"):
        normal = np.where(gap[:, None] > 0, p / np.where(gap > 0, gap, 1.0)[:, None], unit)
    return gap - radius, normal


@dataclass(frozen=True)
class Body:
    """An obstacle's shape about its centre: ``shape`` (:data:`PLANAR` or :data:`SPATIAL`), the
    core ``vertices`` (V, 2) and growth ``radius`` of a planar one (a circle: V = 1 at 0), the
    ``half`` sizes (3,) of a box or the cylinder's half height in ``half[2]``."""

    shape: str
    radius: float = 0.0
    vertices: np.ndarray = field(default_factory=lambda: np.zeros((1, 2)))
    half: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def dim(self) -> int:
        return 2 if self.shape in PLANAR else 3

    @property
    def extent(self) -> float:
        """The farthest point of the body from its centre [m] (a bound for quick checks)."""
        if self.shape in PLANAR:
            return float(np.max(np.linalg.norm(self.vertices, axis=1))) + self.radius
        if self.shape == "sphere":
            return self.radius
        if self.shape == "box":
            return float(np.linalg.norm(self.half))
        return float(np.hypot(self.radius, self.half[2]))
