"""Planar robot models closed by the guidance law: single (4.10) and double (5.12) integrators.

Both map a state and the law's parameters theta to the state derivative, symbolically (for the
MPC's prediction) and numerically over a leading robots axis (for the simulated plant):

- single integrator: state xi (2,),            xi' = kappa(xi, theta);
- double integrator: state [xi, v] (4,),       xi'' = J(kappa) v - k_v (v - kappa)   (5.12),
  with J the exact Jacobian of kappa with respect to position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped
from curvetrack.fields.planar import ParameterizedFieldLaw
from curvetrack.params import Int, Params, PositiveFloat

__all__ = ["ClosedLoopPlant", "PlanarDynamics", "SingleIntegrator", "DoubleIntegrator", "make_dynamics", "Integrator",
           "PlantIntegration"]

Integrator = Literal["euler", "rk4"]


class PlantIntegration(Params):
    """How the true plant is integrated over each MPC cycle (theta held): ``integrator`` and the
    number of ``substeps`` (collisions are checked at every one)."""

    integrator: Literal["rk4", "euler"] = "rk4"
    substeps: Int(gt=0, le=1000) = 10


@runtime_checkable
class ClosedLoopPlant(Protocol):
    """A robot model closed by a parameterized law: x' = f(x, theta)."""

    name: str
    state_dim: int
    law: ParameterizedFieldLaw

    def f_sx(self, state: ca.SX, theta: ca.SX) -> ca.SX:
        """Symbolic state derivative (state_dim,)."""

    def initial_state(self, positions: np.ndarray) -> np.ndarray:
        """States (N, state_dim) at rest at ``positions`` (N, 2)."""

    def trajectory(self, states: np.ndarray, theta: np.ndarray, dt: float, substeps: int,
                   method: Integrator) -> np.ndarray:
        """The states (substeps, N, state_dim) after each of ``substeps`` steps over dt from states
        (N, state_dim), theta (N, 2) held constant."""

    command_kind: str  # what the law commands: "velocity" (single) or "acceleration" (double)

    def command(self, states: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The law's command (N, 2) at states (N, state_dim): the last two components of f."""

    def hold(self, states: np.ndarray, command: np.ndarray, h: float) -> np.ndarray:
        """The states after h with ``command`` (N, 2) held (exact)."""


class PlanarDynamics(Params):
    """Which closed-loop model: ``"single"`` (4.10) or ``"double"`` (5.12) integrators, and the
    double integrator's velocity gain ``kv`` k_v [1/s] (Sec. 5.2)."""

    dynamics: Literal["single", "double"] = "single"
    kv: PositiveFloat = 2.0

    def build(self, law: ParameterizedFieldLaw) -> "ClosedLoopPlant":
        return make_dynamics(self.dynamics, law, kv=self.kv)


def euler_step_sx(f, state: ca.SX, theta: ca.SX, dt: float) -> ca.SX:
    return state + dt * f(state, theta)


def rk4_step_sx(f, state: ca.SX, theta: ca.SX, dt: float) -> ca.SX:
    k1 = f(state, theta)
    k2 = f(state + dt / 2 * k1, theta)
    k3 = f(state + dt / 2 * k2, theta)
    k4 = f(state + dt * k3, theta)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@dataclass(frozen=True)
class _PlanarBase:
    law: ParameterizedFieldLaw
    _steppers: dict = field(default_factory=dict, repr=False, compare=False)

    state_dim = 2

    def f_sx(self, state: ca.SX, theta: ca.SX) -> ca.SX:  # pragma: no cover - abstract
        raise NotImplementedError

    def _tracer(self, n: int, dt: float, substeps: int, method: Integrator) -> ca.Function:
        key = (n, dt, substeps, method)
        if key not in self._steppers:
            state, theta = ca.SX.sym("x", self.state_dim), ca.SX.sym("theta", 2)
            rule = rk4_step_sx if method == "rk4" else euler_step_sx
            h = dt / substeps
            x, out = state, []
            for _ in range(substeps):
                x = rule(self.f_sx, x, theta, h)
                out.append(x)
            single = ca.Function("trace", [state, theta], [ca.vertcat(*out)])
            self._steppers[key] = single.map(n)
        return self._steppers[key]

    def trajectory(self, states, theta, dt, substeps=1, method: Integrator = "rk4") -> np.ndarray:
        """The states after each of ``substeps`` steps over dt, in one call: (substeps, N, state_dim)."""
        states = np.asarray(states, dtype=float)
        theta = np.asarray(theta, dtype=float)
        out = np.asarray(self._tracer(states.shape[0], float(dt), int(substeps), method)(states.T, theta.T))
        return out.reshape(substeps, self.state_dim, states.shape[0]).transpose(0, 2, 1)

    def command(self, states, theta) -> np.ndarray:
        """The law's command (N, 2): what f makes of the state's last two components, the velocity
        xi' (single integrators) or the acceleration v' (double); f evaluated mapped."""
        if "command" not in self._steppers:
            state, theta_sx = ca.SX.sym("x", self.state_dim), ca.SX.sym("theta", 2)
            self._steppers["command"] = Mapped(
                ca.Function("command", [state, theta_sx], [self.f_sx(state, theta_sx)[self.state_dim - 2:]]))
        states = np.asarray(states, dtype=float)
        theta = np.broadcast_to(np.asarray(theta, dtype=float), (states.shape[0], 2))
        return self._steppers["command"](states, theta)[0]

    def hold(self, states, command, h: float) -> np.ndarray:
        """The states after h [s] with ``command`` (N, 2) held: the exact solution of
        xi' = u (single) or xi'' = u (double)."""
        states, command = np.asarray(states, dtype=float), np.asarray(command, dtype=float)
        if self.state_dim == 2:
            return states + h * command
        position, velocity = states[:, :2], states[:, 2:4]
        return np.concatenate([position + h * velocity + 0.5 * h * h * command, velocity + h * command], axis=1)

    def step(self, states, theta, dt, substeps=1, method: Integrator = "rk4"):
        """The states after dt (in ``substeps`` steps): the last of :meth:`trajectory`."""
        return self.trajectory(states, theta, dt, substeps, method)[-1]

    def initial_state(self, positions: np.ndarray) -> np.ndarray:
        """States (N, state_dim) at rest at ``positions`` (N, 2)."""
        positions = np.asarray(positions, dtype=float)
        out = np.zeros((positions.shape[0], self.state_dim))
        out[:, :2] = positions
        return out


@dataclass(frozen=True)
class SingleIntegrator(_PlanarBase):
    """(4.10): xi' = kappa(xi, theta)."""

    name = "single"
    state_dim = 2
    command_kind = "velocity"

    def f_sx(self, state, theta):
        return self.law.kappa_sx(state[0:2], theta)


@dataclass(frozen=True)
class DoubleIntegrator(_PlanarBase):
    """(5.12): xi'' = J(kappa) xi' - k_v (xi' - kappa)."""

    kv: float = PlanarDynamics.model_fields["kv"].default
    name = "double"
    state_dim = 4
    command_kind = "acceleration"

    def f_sx(self, state, theta):
        xy, v = state[0:2], state[2:4]
        kappa = self.law.kappa_sx(xy, theta)
        jac = self.law.jacobian_sx(xy, theta)
        return ca.vertcat(v, ca.mtimes(jac, v) - self.kv * (v - kappa))


def make_dynamics(kind: str, law: ParameterizedFieldLaw, kv: float = PlanarDynamics.model_fields["kv"].default):
    if kind == "single":
        return SingleIntegrator(law)
    if kind == "double":
        return DoubleIntegrator(law, kv=kv)
    raise ValueError(f"unknown dynamics {kind!r}")
