"""Curves: implicit functions whose zero level is the target (block 1 of Fig. 3.1)."""

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.curves.library import NAMED_CURVES, named_curve
from curvetrack.curves.planar import Curve2D, PlanarCurve, curve_from_expression

__all__ = [
    "Curve2D",
    "ExpressionError",
    "NAMED_CURVES",
    "PlanarCurve",
    "curve_from_expression",
    "named_curve",
    "parse",
]
