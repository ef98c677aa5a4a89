"""How the 3-D field's formulas are evaluated: on arrays, or as CasADi expressions to compile.

The field (3.5)-(3.7), the saturation (3.15) and the modulation (3.8)-(3.11) are written once,
in :mod:`curvetrack.fields.spatial` and :mod:`curvetrack.fields.modulation`, on *components*: a
vector is a tuple of its three components, each either an (N,) array (N robots, or P pairs) or
a CasADi SX scalar. Arithmetic is the same for both; the few other operations come from an
:class:`Ops`: :data:`NUMERIC` (NumPy) or :data:`SYMBOLIC` (CasADi, whose generated C
:mod:`curvetrack.fields.compiled` runs). Every operation is written out in the order it rounds
in, so that both evaluations give the same bits (tested).
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import casadi as ca
import numpy as np

__all__ = ["Ops", "NUMERIC", "SYMBOLIC", "ROWS", "dot", "cross", "norm", "columns", "stacked"]


class Ops(NamedTuple):
    where: Callable  # where(condition, if_true, if_false)
    sqrt: Callable
    fabs: Callable
    fmax: Callable
    both: Callable  # logical and


def _kept(value):
    """``value``, kept from CasADi's simplifications that change a result: ``copysign(w, w)`` is
    ``w`` (also -0, NaN and inf), and CasADi does not look through it."""
    return ca.SX.binary(ca.OP_COPYSIGN, value, value)


def _kept_where(condition, if_true, if_false):
    # CasADi folds (c ? x : 0) * y into c ? x y : 0, which is +0 where NumPy's 0 * y is -0 (or
    # NaN for an infinite y)
    return _kept(ca.if_else(condition, if_true, if_false))


def _kept_sqrt(value):
    # CasADi folds sqrt(x)^2 back into x, which need not be what the square of the rounded root is
    return _kept(ca.sqrt(value))


NUMERIC = Ops(np.where, np.sqrt, np.abs, np.maximum, np.logical_and)
SYMBOLIC = Ops(_kept_where, _kept_sqrt, ca.fabs, ca.fmax, ca.logic_and)


def dot(a, b, order: tuple[int, int, int] = (0, 1, 2)):
    """a . b, the products summed in ``order``.

    Where the field used NumPy's ``einsum("ij,ij->i")`` before it was written on components, the
    order is the one einsum summed in, so that the trajectories are kept to the bit: (0, 1, 2)
    for rows laid out column by column (the curve's gradients), (0, 2, 1) for rows laid out row
    by row (einsum's vectorised loop)."""
    first, second, third = order
    return (a[first] * b[first] + a[second] * b[second]) + a[third] * b[third]


ROWS = (0, 2, 1)  # the order einsum summed rows laid out row by row in (see dot)


def norm(a, ops: Ops):
    """|a|, summed in order (as ``np.linalg.norm`` over a row of three)."""
    return ops.sqrt((a[0] * a[0] + a[1] * a[1]) + a[2] * a[2])


def cross(a, b):
    """a x b, as ``np.cross`` computes it."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def columns(rows: np.ndarray) -> tuple:
    """An (N, 3) array as the components of N vectors."""
    return rows[:, 0], rows[:, 1], rows[:, 2]


def stacked(vector) -> np.ndarray:
    """Components (each (N,)) back into an (N, 3) array."""
    return np.column_stack(vector)
