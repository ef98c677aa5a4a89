"""Time-varying curves in 3-D: the intersection of two implicit surfaces (Sec. 3.1, (3.2)-(3.3)).

``alpha1(x, y, t)`` is cylindric (it must not depend on z) and ``alpha2 = sigma z - Phi(x, y, t)``
with a constant ``sigma != 0``. Both come from user text through the safe parser (variables
``x y z t``); their space gradients and time derivatives are exact (CasADi AD). Evaluation is
vectorised over a leading points axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped
from curvetrack.curves.expr import Expression, ExpressionError, parse

__all__ = ["Curve3D", "SurfaceValues", "SpaceCurve", "space_curve_from_expressions", "curve_points"]

VARIABLES = ("x", "y", "z", "t")


class SurfaceValues(NamedTuple):
    """alpha_k, their space gradients and time derivatives at N points.

    ``alpha`` (N, 2), ``gradient`` (N, 2, 3) (row k = grad alpha_k), ``dalpha_dt`` (N, 2).
    """

    alpha: np.ndarray
    gradient: np.ndarray
    dalpha_dt: np.ndarray


@runtime_checkable
class Curve3D(Protocol):
    """What the 3-D guidance field needs from a curve."""

    name: str

    def evaluate(self, points: np.ndarray, t: float) -> SurfaceValues:
        """alpha_1, alpha_2, gradients and time derivatives at ``points`` (N, 3), time ``t``."""


@dataclass(frozen=True)
class SpaceCurve:
    """Gamma(t) = {alpha1 = 0} and {alpha2 = 0} (3.3)."""

    name: str
    alpha1: Expression
    alpha2: Expression
    sigma: float
    _function: ca.Function = field(repr=False, compare=False)
    _mapped: dict = field(default_factory=dict, repr=False, compare=False)  # "function", "alphas": Mapped
    _alphas: ca.Function = field(default=None, repr=False, compare=False)  # (alpha1, alpha2) alone: for drawing
    _level: ca.Function = field(default=None, repr=False, compare=False)  # alpha1 alone: the grid drawing contours

    def evaluate(self, points: np.ndarray, t) -> SurfaceValues:
        """At ``points`` (N, 3) and time ``t`` (scalar, or (N,): one time per point)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        n = points.shape[0]
        if "function" not in self._mapped:
            self._mapped["function"] = Mapped(self._function)
        times = np.broadcast_to(np.asarray(t, dtype=float), (n,)).reshape(n, 1)
        (out,) = self._mapped["function"](points, times)  # (N, 10): alpha (2), gradient rows (6), dalpha_dt (2)
        return SurfaceValues(out[:, 0:2], out[:, 2:8].reshape(n, 2, 3), out[:, 8:10])

    @property
    def surfaces_function(self) -> ca.Function:
        """The surface values of one point as a CasADi function: surfaces(p (3), t) -> alpha (2),
        grad alpha1, grad alpha2 (3 + 3), d alpha / dt (2) (what :meth:`evaluate` maps)."""
        return self._function

    def alpha(self, points: np.ndarray, t: float) -> np.ndarray:
        """(alpha1, alpha2) at ``points`` (N, 3) -> (N, 2)."""
        return self.evaluate(points, t).alpha

    def W(self, points: np.ndarray, t: float) -> float:
        """Convergence function (3.12): sum over robots of alpha1^2 + alpha2^2."""
        return float(np.sum(self.alpha(points, t) ** 2))

    def height(self, xy: np.ndarray, t: float) -> np.ndarray:
        """z on the surface alpha2 = 0 above ``xy`` (M, 2): z = Phi / sigma (alpha2 is linear in z)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ground = np.column_stack([xy, np.zeros(len(xy))])
        return -self.alphas(ground, t)[:, 1] / self.sigma

    def alphas(self, points: np.ndarray, t, first_only: bool = False) -> np.ndarray:
        """(alpha1, alpha2) at ``points`` (N, 3) and time ``t`` (scalar, or (N,): one per point) ->
        (N, 2) (``first_only``: alpha1 alone, (N, 1)), without the gradients :meth:`evaluate`
        computes: what drawing the curve and W over a whole trace need, a fraction of the work."""
        function = self._level if first_only else self._alphas
        if function is None:
            values = self.alpha(points, t)
            return values[:, :1] if first_only else values
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        key = "level" if first_only else "alphas"
        if key not in self._mapped:
            self._mapped[key] = Mapped(function)
        times = np.broadcast_to(np.asarray(t, dtype=float), (len(points),)).reshape(-1, 1)
        (out,) = self._mapped[key](points, times)
        return out


def _symbols():
    return {name: ca.SX.sym(name) for name in VARIABLES}


def space_curve_from_expressions(alpha1: str, alpha2: str, name: str | None = None) -> SpaceCurve:
    """A curve from user text; refuses (:class:`ExpressionError`) what Sec. 3.1 excludes.

    ``alpha1`` must not depend on z; ``alpha2`` must be ``sigma z - Phi(x, y, t)`` with a
    constant, non-zero sigma.
    """
    first = parse(alpha1, variables=VARIABLES)
    second = parse(alpha2, variables=VARIABLES)
    symbols = _symbols()
    point = ca.vertcat(symbols["x"], symbols["y"], symbols["z"])
    everything = ca.vertcat(point, symbols["t"])
    a1, a2 = first.to_casadi(symbols), second.to_casadi(symbols)
    if ca.depends_on(a1, symbols["z"]):
        raise ExpressionError("alpha1 must not depend on z (its level surfaces are cylinders, Sec. 3.1)")
    slope = ca.jacobian(a2, symbols["z"])
    if ca.depends_on(slope, everything):
        raise ExpressionError("alpha2 must be sigma*z - Phi(x, y, t) with a constant sigma (3.2)")
    sigma = float(ca.Function("sigma", [everything], [slope])(np.zeros(4)))
    if not np.isfinite(sigma) or sigma == 0.0:
        raise ExpressionError(f"alpha2: the coefficient sigma of z must be non-zero and finite (got {sigma})")
    alphas = ca.vertcat(a1, a2)
    gradient = ca.jacobian(alphas, point)  # (2, 3)
    dalpha_dt = ca.jacobian(alphas, symbols["t"])
    function = ca.Function(
        "surfaces",
        [point, symbols["t"]],
        [ca.vertcat(alphas, ca.reshape(gradient.T, 6, 1), dalpha_dt)],
    )
    return SpaceCurve(name=name or f"{alpha1} ; {alpha2}", alpha1=first, alpha2=second, sigma=sigma, _function=function,
                      _alphas=ca.Function("alphas", [point, symbols["t"]], [alphas]),
                      _level=ca.Function("level", [point, symbols["t"]], [a1]))


def curve_points(curve: SpaceCurve, t: float, bounds: tuple[float, float, float, float],
                 resolution: int = 300) -> list[np.ndarray]:
    """Points of Gamma(t) (3.3) as (M, 3) polylines: the zero set of alpha1 on an xy grid inside
    ``bounds`` (contourpy), lifted onto alpha2 = 0 (z = the surface's height there)."""
    import contourpy

    xs = np.linspace(bounds[0], bounds[1], resolution)
    ys = np.linspace(bounds[2], bounds[3], resolution)
    gx, gy = np.meshgrid(xs, ys)
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    with np.errstate(all="ignore"):
        alpha1 = np.ma.masked_invalid(curve.alphas(grid, t, first_only=True)[:, 0].reshape(gx.shape))
    lines = [np.asarray(line) for line in contourpy.contour_generator(xs, ys, alpha1).lines(0.0) if len(line) > 1]
    if not lines:
        return []
    z = curve.height(np.concatenate(lines), t)  # every line's height in one call
    ends = np.cumsum([len(line) for line in lines])[:-1]
    return [np.column_stack([line, height]) for line, height in zip(lines, np.split(z, ends))]
