"""The parameterized planar vector-field law (4.18)/(5.6).

    kappa(xi, theta) = theta_1 G(alpha) grad(alpha)/|grad(alpha)| + theta_2 gradH(alpha)/|gradH(alpha)|

with ``gradH = [-d alpha/dy, d alpha/dx]`` (the Hamiltonian field, orthogonal to the gradient)
and ``G(b) = tanh(-b)`` (5.6) by default (``"linear"``: G(b) = -b, the simplest choice of (4.13)).
The normalisation uses ``sqrt(|grad|^2 + eps^2)`` so that the law and its derivatives stay
finite at the curve's singular points (eps = 1e-9 changes nothing measurable elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped
from curvetrack.curves.planar import Curve2D
from curvetrack.params import Params

__all__ = ["GuidanceLaw2D", "LawSettings", "ParameterizedFieldLaw"]

Convergence = Literal["tanh", "linear"]


class LawSettings(Params):
    """The law's convergence function G: ``"tanh"`` (5.6) or ``"linear"`` (-alpha, (4.13))."""

    convergence: Convergence = "tanh"


@runtime_checkable
class GuidanceLaw2D(Protocol):
    """A parameterized planar guidance law: velocity command from position and parameters."""

    def kappa_sx(self, xy: ca.SX, theta: ca.SX) -> ca.SX:
        """Symbolic velocity command (2,) at ``xy`` (2,) with parameters ``theta`` (2,)."""

    def velocity(self, positions: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Velocities (N, 2) for positions (N, 2) and parameters (N, 2)."""


@dataclass(frozen=True)
class ParameterizedFieldLaw:
    """Law (5.6) on a planar curve."""

    curve: Curve2D
    convergence: Convergence = LawSettings().convergence
    gradient_epsilon: float = 1e-9
    _functions: dict = field(default_factory=dict, repr=False, compare=False)

    def _symbolic(self) -> dict[str, ca.Function]:
        """kappa and its Jacobian as CasADi functions of pure symbols (built once).

        Differentiation needs purely symbolic arguments; callers pass any SX expression to
        these functions, which CasADi inlines.
        """
        if "kappa" not in self._functions:
            xy, theta = ca.SX.sym("xy", 2), ca.SX.sym("theta", 2)
            alpha = self.curve.alpha_sx(xy)
            grad = ca.gradient(alpha, xy)
            grad_h = ca.vertcat(-grad[1], grad[0])
            norm = ca.sqrt(ca.sumsqr(grad) + self.gradient_epsilon**2)
            g = ca.tanh(-alpha) if self.convergence == "tanh" else -alpha
            normal, tangent = g * grad / norm, grad_h / norm
            kappa = theta[0] * normal + theta[1] * tangent
            jac = ca.jacobian(kappa, xy)
            self._functions.update(
                kappa=ca.Function("kappa", [xy, theta], [kappa]),
                jacobian=ca.Function("jacobian", [xy, theta], [jac]),
                jacobian_flat=ca.Function("jacobian_flat", [xy, theta], [ca.reshape(jac.T, 4, 1)]),
            )
        return self._functions

    def kappa_sx(self, xy: ca.SX, theta: ca.SX) -> ca.SX:
        return self._symbolic()["kappa"](xy, theta)

    def jacobian_sx(self, xy: ca.SX, theta: ca.SX) -> ca.SX:
        """Exact Jacobian d kappa / d xi (2, 2), by automatic differentiation."""
        return self._symbolic()["jacobian"](xy, theta)

    def _evaluate(self, which: str, positions: np.ndarray, theta: np.ndarray) -> np.ndarray:
        positions = np.asarray(positions, dtype=float)
        theta = np.broadcast_to(np.asarray(theta, dtype=float), positions.shape)
        mapped = self._functions.get(f"mapped {which}")
        if mapped is None:
            mapped = self._functions[f"mapped {which}"] = Mapped(self._symbolic()[which])
        return mapped(positions.reshape(-1, 2), theta.reshape(-1, 2))[0]

    def velocity(self, positions: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """kappa for positions (..., 2) and parameters broadcastable to them -> (..., 2)."""
        positions = np.asarray(positions, dtype=float)
        return self._evaluate("kappa", positions, theta).reshape(positions.shape)

    def jacobian(self, positions: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """d kappa / d xi for positions (..., 2) -> (..., 2, 2), [..., row, column]."""
        positions = np.asarray(positions, dtype=float)
        return self._evaluate("jacobian_flat", positions, theta).reshape(positions.shape + (2,))
