"""Seeded starts: robots placed uniformly in a box, pairwise apart, and perturbed; the check
that given starts are not in contact; and the pairs of points within a distance (for the
starts, the modulation's neighbour sets). Linear in the robot count (a grid of the separation)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from curvetrack.params import ScenarioError

__all__ = ["sample_positions", "packing_bound", "perturb", "starts_in_contact", "pairs_within", "prepare_pairs",
           "load_kd_tree", "all_pairs", "DENSE_PAIRS"]

# Up to this many points every pair is measured: no slower than a k-d tree for so few, and SciPy
# is not imported (`python -X importtime -c "import scipy.spatial"`: about a third of a second).
DENSE_PAIRS = 16


@lru_cache(maxsize=64)
def all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of the pairs i < j of n points (cached)."""
    return np.triu_indices(n, 1)


def load_kd_tree() -> None:
    """Load SciPy's k-d tree now (about a third of a second, see ``DENSE_PAIRS``), so that a loop's
    first step does not: what sets up a loop that pairs points with it calls this (the import had
    fallen into a 64-quadrotor run's first field period, and into every DMPC run's first cycle)."""
    import scipy.spatial  # noqa: F401


def prepare_pairs(count: int) -> None:
    """Load now what :func:`pairs_within` will need for ``count`` points (the k-d tree beyond
    ``DENSE_PAIRS``: :func:`load_kd_tree`)."""
    if count > DENSE_PAIRS:
        load_kd_tree()


def pairs_within(points: np.ndarray, distance: float) -> np.ndarray:
    """The pairs (P, 2), i < j, of ``points`` (N, d) at most ``distance`` apart: every pair
    measured up to ``DENSE_PAIRS`` points (in the order of i, then j), a k-d tree beyond."""
    points = np.asarray(points, dtype=float)
    if len(points) <= DENSE_PAIRS:
        rows, cols = all_pairs(len(points))
        offset = points[rows] - points[cols]
        within = np.einsum("pk,pk->p", offset, offset) <= distance * distance
        return np.column_stack([rows[within], cols[within]])
    from scipy.spatial import cKDTree

    return cKDTree(points).query_pairs(distance, output_type="ndarray")


def starts_in_contact(positions, radius: float) -> str | None:
    """Why the given start ``positions`` (N, d) cannot be used: two robots closer than 2 radius
    (they would start in collision), or None."""
    points = np.asarray(positions, dtype=float)
    if len(points) < 2:
        return None
    pairs = pairs_within(points, 2 * radius)
    gaps = np.linalg.norm(points[pairs[:, 0]] - points[pairs[:, 1]], axis=1) if len(pairs) else np.zeros(0)
    if not len(pairs) or gaps.min() >= 2 * radius:  # exactly 2 radius apart: touching, not in contact
        return None
    i, j = sorted(int(k) for k in pairs[np.argmin(gaps)])
    gap = float(gaps.min())
    return (f"positions: robots {i} and {j} start {gap:.3g} m apart, closer than 2 radius = {2 * radius:g} m "
            "(in collision)")


def packing_bound(count: int, box, min_separation: float) -> int | None:
    """The most points that fit pairwise ``min_separation`` apart in ``box`` (an upper bound:
    balls of radius s/2 around them are disjoint, inside the box grown by s/2 on each side, and
    fill at most the densest packing's share of it), or None when there is no bound (s = 0)."""
    if min_separation <= 0:
        return None
    extents = [hi - lo for lo, hi in zip(box[0::2], box[1::2])]
    dims = [e for e in extents if e > 0]
    volume = float(np.prod([e + min_separation for e in dims]))
    ball = {1: 1.0, 2: np.pi / 4, 3: np.pi / 6}[len(dims)] * min_separation ** len(dims)
    density = {1: 1.0, 2: np.pi / (2 * np.sqrt(3)), 3: np.pi / np.sqrt(18)}[len(dims)]
    return int(density * volume / ball) + 1


def sample_positions(rng: np.random.Generator, count: int, box, min_separation: float, attempts: int = 200,
                     clear=None) -> np.ndarray:
    """``count`` points uniform in ``box`` = (xmin, xmax, ymin, ymax[, zmin, zmax]), pairwise at
    least ``min_separation`` apart (sequential rejection sampling, seeded); with ``clear``, a
    function of candidates (C, dim) -> (C,) bool, only the candidates it accepts (clear of the
    obstacles: the same draws as without it wherever it accepts them all).

    Linear in ``count``: a candidate is compared only with the points in the neighbouring cells
    of a grid of cell size ``min_separation``; a count that cannot fit in the box at all is
    refused at once (:func:`packing_bound`)."""
    low, high = np.asarray(box[0::2], dtype=float), np.asarray(box[1::2], dtype=float)
    dim = len(low)
    bound = packing_bound(count, box, min_separation)
    if bound is not None and count > bound:
        raise ScenarioError(f"robots.count: {count} robots {min_separation:g} m apart cannot fit in the start box "
                            f"{list(box)} (at most {bound})")
    points = np.empty((count, dim))
    placed = 0
    cell = min_separation if min_separation > 0 else 1.0
    grid: dict[tuple, list[int]] = {}
    offsets = [tuple(o) for o in np.stack(np.meshgrid(*[[-1, 0, 1]] * dim), axis=-1).reshape(-1, dim)]
    limit = min_separation**2
    for _ in range(attempts):
        candidates = rng.uniform(low, high, size=(max(4 * (count - placed), 16), dim))
        keys = np.floor((candidates - low) / cell).astype(np.int64)
        allowed = np.ones(len(candidates), dtype=bool) if clear is None else np.asarray(clear(candidates), dtype=bool)
        for candidate, key, ok in zip(candidates, map(tuple, keys), allowed):
            if not ok:
                continue
            if min_separation > 0:
                near = [k for o in offsets for k in grid.get(tuple(a + b for a, b in zip(key, o)), ())]
                if near and np.min(np.sum((points[near] - candidate) ** 2, axis=1)) < limit:
                    continue
            points[placed] = candidate
            grid.setdefault(key, []).append(placed)
            placed += 1
            if placed == count:
                return points
    beside = " clear of the obstacles" if clear is not None else ""
    raise ScenarioError(
        f"robots.count: cannot place {count} robots {min_separation:g} m apart{beside} in the start box {list(box)}"
    )


def perturb(rng: np.random.Generator, points: np.ndarray, radius: float) -> np.ndarray:
    """Each point moved by a vector drawn uniformly from the ball of ``radius`` [m] (seeded)."""
    if radius <= 0:
        return points
    count, dim = points.shape
    direction = rng.normal(size=(count, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = radius * rng.uniform(size=(count, 1)) ** (1.0 / dim)
    return points + direction * length
