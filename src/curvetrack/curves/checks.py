"""Checks that a user's curve can guide robots from where they start.

A field built on alpha needs alpha and its gradient finite where the robots are, alpha must
depend on the position, and its zero set (the curve) must exist: a curve such as
``x**2 + y**2 + 1`` has none, and the robots would be driven nowhere. These checks run once,
before a simulation, and return a one-line reason (None: nothing wrong).
"""

from __future__ import annotations

from typing import Callable, Optional

import casadi as ca
import numpy as np

from curvetrack.params import ScenarioError

__all__ = ["first_non_finite", "zero_set_problem", "search_region", "check_planar_curve", "check_space_curve"]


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

    from scipy.optimize import minimize  # only here, where the grid found no sign change

    for start in grid[np.argsort(sign * values)[:5]]:
        found = minimize(objective, start, method="Nelder-Mead",
                         options={"initial_simplex": start + step * np.array([[0, 0], [1, 0], [0, 1]]),
                                  "xatol": 1e-10, "fatol": 1e-14 * scale, "maxiter": 2000})
        if found.fun <= 1e-9 * scale:
            return None
    bounds = ", ".join(f"{v:g}" for v in region)
    return f"has no zero in [{bounds}] (alpha {'> 0' if sign > 0 else '< 0'} there): the curve is empty"


def check_planar_curve(curve, positions: np.ndarray, box=None) -> None:
    """Refuse (:class:`~curvetrack.params.ScenarioError`, ``curve.expr``) a curve the robots
    cannot be guided to: alpha constant, alpha or its gradient not finite at a start, or no zero
    set near the starts."""
    xy = ca.SX.sym("xy", 2)
    if not ca.depends_on(curve.alpha_sx(xy), xy):
        raise ScenarioError("curve.expr: alpha is constant (it must depend on x or y)")
    robot = first_non_finite(curve.alpha(positions), curve.gradient(positions))
    if robot is not None:
        where = ", ".join(f"{v:g}" for v in positions[robot])
        raise ScenarioError(f"curve.expr: alpha or its gradient is not finite at robot {robot}'s start ({where})")
    problem = zero_set_problem(curve.alpha, search_region(positions, box))
    if problem:
        raise ScenarioError(f"curve.expr: alpha {problem}")


def check_space_curve(curve, positions: np.ndarray, box=None) -> None:
    """Refuse (:class:`ScenarioError`, ``curve.alpha1``) a curve the vehicles cannot be guided to:
    alpha1 constant in x, y; the surfaces, gradients or time derivatives not finite at a start
    (t = 0); or alpha1 with no zero near the starts at t = 0 (the curve is empty there)."""
    if _constant_in_xy(curve):
        raise ScenarioError("curve.alpha1: alpha1 is constant in x and y (its zero set is no cylinder)")
    values = curve.evaluate(positions, 0.0)
    vehicle = first_non_finite(values.alpha, values.gradient, values.dalpha_dt)
    if vehicle is not None:
        where = ", ".join(f"{v:g}" for v in positions[vehicle])
        raise ScenarioError(f"curve.alpha1: the surfaces or their derivatives are not finite at vehicle {vehicle}'s "
                            f"start ({where}) at t = 0")
    region = search_region(positions[:, :2], None if box is None else box[:4])
    problem = zero_set_problem(lambda xy: curve.evaluate(np.column_stack([xy, np.zeros(len(xy))]), 0.0).alpha[:, 0],
                               region)
    if problem:
        raise ScenarioError(f"curve.alpha1: alpha1 at t = 0 {problem}")


def _constant_in_xy(curve) -> bool:
    x, y, z, t = (ca.SX.sym(n) for n in "xyzt")
    alpha1 = curve.alpha1.to_casadi({"x": x, "y": y, "z": z, "t": t})
    return not ca.depends_on(alpha1, ca.vertcat(x, y))
