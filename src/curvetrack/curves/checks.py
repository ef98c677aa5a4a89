"""Checks that a user's curve can guide robots from where they start.

A field built on alpha needs alpha and its gradient finite where the robots are, alpha must
depend on the position, and its zero set (the curve) must exist: a curve such as
``x**2 + y**2 + 1`` has none, and the robots would be driven nowhere. These checks run once,
before a simulation, and return a one-line reason (None: nothing wrong).
"""

from __future__ import annotations

from typing import Callable, Optional

import numpy as np
from scipy.optimize import minimize

__all__ = ["first_non_finite", "zero_set_problem", "search_region"]


def first_non_finite(*values: np.ndarray) -> Optional[int]:
    """The first row (robot) at which any of ``values`` (each (N, ...)) is not finite."""
    bad = np.zeros(np.shape(values[0])[0], dtype=bool)
    for value in values:
        value = np.asarray(value, dtype=float)
        bad |= ~np.all(np.isfinite(value.reshape(value.shape[0], -1)), axis=1)
    hits = np.nonzero(bad)[0]
    return int(hits[0]) if len(hits) else None


def search_region(points: np.ndarray, box=None, widen: float = 10.0, at_least: float = 20.0):
    """A square in which to look for the curve: around the starts (or the start box), ``widen``
    times as wide and at least ``at_least`` m across."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    low, high = points.min(axis=0), points.max(axis=0)
    if box is not None:
        low, high = np.minimum(low, [box[0], box[2]]), np.maximum(high, [box[1], box[3]])
    centre, half = (low + high) / 2, max(float(np.max(high - low)) / 2 * widen, at_least / 2)
    return centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half


def zero_set_problem(alpha: Callable[[np.ndarray], np.ndarray], region, resolution: int = 161) -> Optional[str]:
    """Why ``alpha`` ((M, 2) -> (M,)) has no zero in ``region`` = (xmin, xmax, ymin, ymax), or None.

    A sign change on a grid, or a grid value that is zero, settles it; otherwise alpha keeps one
    sign on the grid, and a local search from its smallest values looks for a zero between the
    grid points (a small curve, or one alpha only touches such as ``(x**2 + y**2 - 1)**2``)."""
    xs = np.linspace(region[0], region[1], resolution)
    ys = np.linspace(region[2], region[3], resolution)
    grid = np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)
    with np.errstate(all="ignore"):
        values = np.asarray(alpha(grid), dtype=float).ravel()
    finite = np.isfinite(values)
    if not finite.any():
        return "is not finite anywhere near the robots"
    values, grid = values[finite], grid[finite]
    if values.min() <= 0.0 <= values.max():
        return None
    sign = 1.0 if values.min() > 0 else -1.0
    scale = float(np.median(np.abs(values))) or 1.0
    step = (region[1] - region[0]) / (resolution - 1)

    def objective(point):
        with np.errstate(all="ignore"):
            value = sign * float(np.asarray(alpha(point.reshape(1, 2))).ravel()[0])
        return value if np.isfinite(value) else np.inf

    for start in grid[np.argsort(sign * values)[:5]]:
        found = minimize(objective, start, method="Nelder-Mead",
                         options={"initial_simplex": start + step * np.array([[0, 0], [1, 0], [0, 1]]),
                                  "xatol": 1e-10, "fatol": 1e-14 * scale, "maxiter": 2000})
        if found.fun <= 1e-9 * scale:
            return None
    bounds = ", ".join(f"{v:g}" for v in region)
    return f"has no zero in [{bounds}] (alpha {'> 0' if sign > 0 else '< 0'} there): the curve is empty"
