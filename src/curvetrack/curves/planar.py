"""Planar curves: the zero level set of an implicit function alpha(x, y).

A curve carries its symbolic alpha (CasADi SX), so that laws, Jacobians and optimal-control
problems built on it get exact derivatives by automatic differentiation, never finite
differences. Numeric evaluation is vectorised over a leading points axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped
from curvetrack.curves.expr import Expression, parse

__all__ = ["zero_set", "Curve2D", "PlanarCurve", "curve_from_expression"]


@runtime_checkable
class Curve2D(Protocol):
    """What the planar guidance laws need from a curve."""

    name: str

    def alpha_sx(self, xy: ca.SX) -> ca.SX:
        """Symbolic alpha at a symbolic point ``xy`` (2,)."""

    def alpha(self, points: np.ndarray) -> np.ndarray:
        """alpha at ``points`` (..., 2) -> (...)."""

    def gradient(self, points: np.ndarray) -> np.ndarray:
        """Exact gradient of alpha at ``points`` (..., 2) -> (..., 2)."""


def _rows(mapped: Mapped, points: np.ndarray) -> np.ndarray:
    """A function of one point ``(2,)`` on ``points`` (..., 2): (M, m), one row per point."""
    points = np.asarray(points, dtype=float)
    return mapped(points.reshape(-1, points.shape[-1]))[0]


@dataclass(frozen=True)
class PlanarCurve:
    """The curve alpha(x, y) = 0, alpha > 0 outside and < 0 inside.

    Build it with :func:`curve_from_expression` (user text through the safe parser) or from
    :mod:`curvetrack.curves.library`.
    """

    name: str
    expression: Expression
    _functions: dict = field(default_factory=dict, repr=False, compare=False)

    def alpha_sx(self, xy: ca.SX) -> ca.SX:
        return self.expression.to_casadi({"x": xy[0], "y": xy[1]})

    def _function(self, which: str) -> Mapped:
        """alpha, its gradient and its Hessian as CasADi functions (mapped over points), built together once."""
        if not self._functions:
            xy = ca.SX.sym("xy", 2)
            alpha = self.alpha_sx(xy)
            hessian, gradient = ca.hessian(alpha, xy)
            for name, out in (("alpha", alpha), ("gradient", gradient), ("hessian", ca.reshape(hessian, 4, 1))):
                self._functions[name] = Mapped(ca.Function(name, [xy], [out]))
        return self._functions[which]

    def alpha(self, points: np.ndarray) -> np.ndarray:
        return _rows(self._function("alpha"), points)[..., 0].reshape(np.shape(points)[:-1])

    def gradient(self, points: np.ndarray) -> np.ndarray:
        return _rows(self._function("gradient"), points).reshape(np.shape(points))

    def hessian(self, points: np.ndarray) -> np.ndarray:
        """Exact Hessian of alpha, (..., 2) -> (..., 2, 2)."""
        return _rows(self._function("hessian"), points).reshape(np.shape(points)[:-1] + (2, 2))

    def distance(self, points: np.ndarray) -> np.ndarray:
        """The distance of ``points`` (..., 2) to the curve to first order, |alpha| / |grad alpha|
        [m] (nan where alpha is not finite)."""
        with np.errstate(all="ignore"):
            return np.abs(self.alpha(points)) / np.maximum(np.linalg.norm(self.gradient(points), axis=-1), 1e-9)

    def W(self, points: np.ndarray) -> np.ndarray:
        """The convergence function (5.7): sum over robots of alpha^2; points (..., N, 2)."""
        return np.sum(self.alpha(points) ** 2, axis=-1)


def curve_from_expression(text: str, name: str | None = None) -> PlanarCurve:
    """A planar curve from user text such as ``"x**2 + y**2 - 4"`` (variables x, y)."""
    expression = parse(text, variables=("x", "y"))
    return PlanarCurve(name=name or text, expression=expression)


def zero_set(curve, bounds: tuple[float, float, float, float], resolution: int = 300) -> list[np.ndarray]:
    """The curve alpha(x, y) = 0 inside ``bounds`` = (xmin, xmax, ymin, ymax) as (M, 2)
    polylines (marching squares on a ``resolution``-square grid, contourpy)."""
    import contourpy

    xs = np.linspace(bounds[0], bounds[1], resolution)
    ys = np.linspace(bounds[2], bounds[3], resolution)
    with np.errstate(all="ignore"):
        alpha = curve.alpha(np.stack(np.meshgrid(xs, ys), axis=-1))
    alpha = np.ma.masked_invalid(alpha)
    lines = contourpy.contour_generator(xs, ys, alpha).lines(0.0)
    return [np.asarray(line) for line in lines if len(line) > 1]
