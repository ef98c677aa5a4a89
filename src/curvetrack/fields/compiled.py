"""The 3-D field compiled: the one definition of (3.5)-(3.7), (3.11) and (3.15) as generated C.

The formulas of :mod:`curvetrack.fields.spatial` and :mod:`curvetrack.fields.modulation` are
evaluated on CasADi symbols (:data:`~curvetrack.fields.ops.SYMBOLIC`) into three functions — the
terms of one robot, the factors of one pair, the modulated and saturated field of one robot —
compiled with the curve's own surfaces function and a small driver (``field_driver.c``) into
one library (:func:`curvetrack.codegen.compile_library`, cached). Every operation rounds as the
array evaluation's does, so both give the same bits (tests/test_field_compiled.py); the array
evaluation is what runs where there is no C compiler.
"""

from __future__ import annotations

import ctypes
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np

from curvetrack.codegen import compile_library
from curvetrack.fields.modulation import modulated, pair_factors
from curvetrack.fields.ops import SYMBOLIC
from curvetrack.fields.spatial import saturated, terms_of, combined

__all__ = ["CompiledField", "field_functions"]

_DRIVER = Path(__file__).with_name("field_driver.c")


def _split(vector, sizes):
    """A symbolic vector as consecutive tuples of its components, of ``sizes``."""
    out, start = [], 0
    for size in sizes:
        out.append(tuple(vector[start + k] for k in range(size)))
        start += size
    return out


def _components(vector) -> tuple:
    return _split(vector, (vector.numel(),))[0]


def field_functions() -> list[ca.Function]:
    """The three functions of one robot or one pair the driver calls (besides the curve's)."""
    s = ca.SX.sym("s", 10)
    alpha, g1, g2, rate = _split(s, (2, 3, 3, 2))
    terms = terms_of(alpha[0], alpha[1], g1, g2, rate[0], rate[1], SYMBOLIC)
    field_terms = ca.Function("field_terms", [s], [ca.vertcat(*(v for term in terms for v in term))])

    p_i, p_j = ca.SX.sym("p_i", 3), ca.SX.sym("p_j", 3)
    a_i, a_j = ca.SX.sym("alpha_i", 2), ca.SX.sym("alpha_j", 2)
    t_i, t_j = ca.SX.sym("tangent_i", 3), ca.SX.sym("tangent_j", 3)
    j_first, settings = ca.SX.sym("j_first"), ca.SX.sym("settings", 3)
    constants = SimpleNamespace(augmented_radius=settings[0], range=settings[1], epsilon=settings[2])
    factors = pair_factors(*map(_components, (p_i, p_j, a_i, a_j, t_i, t_j)), j_first, constants, SYMBOLIC)
    field_pair = ca.Function("field_pair", [p_i, p_j, a_i, a_j, t_i, t_j, j_first, settings], [ca.vertcat(*factors)])

    packed, xi, v_max = ca.SX.sym("terms", 12), ca.SX.sym("xi", 4), ca.SX.sym("v_max")
    mods = modulated(_components(xi))
    raw = combined(_split(packed, (3, 3, 3, 3)), *mods)
    velocity = saturated(raw, v_max, SYMBOLIC)
    field_finish = ca.Function("field_finish", [packed, xi, v_max], [ca.vertcat(*raw), ca.vertcat(*velocity),
                                                                       ca.vertcat(*mods)])
    return [field_terms, field_pair, field_finish]


class CompiledField:
    """The field of a curve whose surfaces are a CasADi function ``surfaces(p, t)`` (10 values),
    compiled; :class:`~curvetrack.codegen.CompileError` where it cannot be."""

    def __init__(self, surfaces: ca.Function):
        if surfaces.name() != "surfaces" or surfaces.size1_out(0) != 10:
            raise ValueError("CompiledField: a function surfaces(p, t) -> (10) expected")
        # dense: the structural zeros of the gradients (alpha1 has no z) as the zeros that the
        # array evaluation (codegen.Mapped) gives
        point, time = ca.SX.sym("p", 3), ca.SX.sym("t")
        dense = ca.Function("surfaces", [point, time], [ca.densify(surfaces(point, time))])
        library = ctypes.CDLL(str(compile_library("field", [dense, *field_functions()], (_DRIVER,))))
        library.ct_field.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_double] + [ctypes.c_void_p] * 8
        self._library = library

    def __call__(self, positions: np.ndarray, t: float, pair_i: np.ndarray, pair_j: np.ndarray, settings) -> tuple:
        """At ``positions`` (N, 3), time ``t``, with the directed pairs (P,): (surface values (N,
        10), raw (N, 3), velocity (N, 3), modulation (N, 4): mu, lambda, varrho, iota)."""
        positions = np.ascontiguousarray(positions, dtype=float)
        n = positions.shape[0]
        pair_i = np.ascontiguousarray(pair_i, dtype=np.int64)
        pair_j = np.ascontiguousarray(pair_j, dtype=np.int64)
        constants = np.array([settings.augmented_radius, settings.range, settings.epsilon, settings.v_max], dtype=float)
        surf, raw, velocity, modulation = np.empty((n, 10)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
        done = self._library.ct_field(n, len(pair_i), float(t), *(a.ctypes.data for a in (
            constants, positions, pair_i, pair_j, surf, raw, velocity, modulation)))
        if done < 0:
            raise MemoryError("ct_field: out of memory")
        return surf, raw, velocity, modulation
