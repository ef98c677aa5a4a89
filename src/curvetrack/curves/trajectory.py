"""Time-parameterised references xi_r(t), psi_r(t) (the figure-eight of Sec. 5.1.1).

The position comes from user text (variable ``t``) through the safe parser; its 1st-4th time
derivatives are exact (CasADi AD), as the backstepping controller needs xi_r up to the snap.
The yaw is either ``"velocity"`` -- psi_r = atan2(y_r', x_r') with its exact derivatives, as
in Sec. 5.1.1 -- or another expression of t.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from curvetrack.curves.expr import Expression, parse

__all__ = ["TimeReference", "reference_from_expressions", "smoothstep", "FIGURE_EIGHT"]

FIGURE_EIGHT = {"x": "0.5*cos(pi*t/40)", "y": "0.5*sin(pi*t/20)", "z": "2 - 0.5*cos(pi*t/40)", "yaw": "velocity"}


@dataclass(frozen=True)
class TimeReference:
    """``evaluate(t)`` -> position derivatives (5, 3) (orders 0..4) and yaw derivatives (3,) (orders 0..2)."""

    expressions: tuple[Expression, Expression, Expression]
    yaw: str
    _function: ca.Function = field(repr=False, compare=False)

    def evaluate(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        out = np.asarray(self._function(float(t))).ravel()
        return out[:15].reshape(5, 3), out[15:18]

    def evaluate_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`evaluate` at many times in one call: (K,) -> (K, 18) = [position derivatives 0-4, yaw 0-2]."""
        times = np.asarray(times, dtype=float).ravel()
        with np.errstate(all="ignore"):
            return np.asarray(self._function.map(len(times))(times[None, :])).T

    def first_non_finite(self, times: np.ndarray) -> float | None:
        """The first of ``times`` at which the reference or a derivative is not finite, else None."""
        times = np.asarray(times, dtype=float).ravel()
        with np.errstate(all="ignore"):
            out = np.asarray(self._function.map(len(times))(times[None, :]))
        bad = ~np.all(np.isfinite(out), axis=0)
        return float(times[np.argmax(bad)]) if bad.any() else None


def smoothstep(tau):
    """s(tau) = tau^5 (126 - 420 tau + 540 tau^2 - 315 tau^3 + 70 tau^4) on [0, 1]: s(0) = 0,
    s(1) = 1, and its 1st-4th derivatives vanish at both ends (the controller needs the
    reference up to the snap, so a blend with it keeps every derivative continuous)."""
    return tau**5 * (126 - 420 * tau + 540 * tau**2 - 315 * tau**3 + 70 * tau**4)


def reference_from_expressions(x: str, y: str, z: str, yaw: str = "velocity", start=None, start_yaw: float = 0.0,
                               ramp: float = 0.0) -> TimeReference:
    """A reference from text such as ``x = "0.5*cos(pi*t/40)"``; ``yaw`` is "velocity" or an expression of t.

    ``ramp`` > 0 [s] blends the reference in from the vehicle's ``start`` (3,) and ``start_yaw``:
    xi_b(t) = start + s(t / ramp) (xi_r(t) - start), the heading likewise between the unit
    vectors of start_yaw and psi_r(t) (:func:`smoothstep`); from t = ramp on it is xi_r itself.
    ``ramp = 0`` is the reference as written."""
    t = ca.SX.sym("t")
    parsed = tuple(parse(text, variables=("t",)) for text in (x, y, z))
    target = ca.vertcat(*(e.to_casadi({"t": t}) for e in parsed))
    if yaw == "velocity":
        velocity = ca.jacobian(target, t)
        psi = ca.atan2(velocity[1], velocity[0])
    else:
        psi = parse(yaw, variables=("t",)).to_casadi({"t": t})
    position = target
    if ramp > 0:
        if start is None:
            raise ValueError("a ramped reference needs the vehicle's start")
        blend = smoothstep(ca.fmin(ca.fmax(t / ramp, 0.0), 1.0))
        origin = ca.DM(np.asarray(start, dtype=float).reshape(3))
        position = origin + blend * (target - origin)
        psi = ca.atan2((1 - blend) * np.sin(start_yaw) + blend * ca.sin(psi),
                       (1 - blend) * np.cos(start_yaw) + blend * ca.cos(psi))
    derivatives = [position]
    for _ in range(4):
        derivatives.append(ca.jacobian(derivatives[-1], t))
    psi_dot = ca.jacobian(psi, t)
    psi_ddot = ca.jacobian(psi_dot, t)
    outputs = ca.vertcat(*derivatives, psi, psi_dot, psi_ddot)
    function = ca.Function("reference", [t], [outputs])
    return TimeReference(expressions=parsed, yaw=yaw, _function=function)
