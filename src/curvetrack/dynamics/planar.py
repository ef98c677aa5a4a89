"""Planar robot models closed by the guidance law: single (4.10) and double (5.12) integrators,
and unicycles (ground robots, fixed-wing aircraft).

Each maps a state and the law's parameters theta to the state derivative, symbolically (for the
MPC's prediction) and numerically over a leading robots axis (for the simulated plant):

- single integrator: state xi (2,),            xi' = kappa(xi, theta);
- double integrator: state [xi, v] (4,),       xi'' = J(kappa) v - k_v (v - kappa)   (5.12),
  with J the exact Jacobian of kappa with respect to position;
- unicycle: state [x, y, psi] (3,), commands (v, omega): the law's velocity kappa at the point
  ``look_ahead`` ahead, q = xi + l (cos psi, sin psi), realised exactly by v = h . kappa and
  omega = h_perp . kappa / l (h the heading, h_perp it turned by 90 degrees; the Robotarium's
  si_to_uni), then clipped to min_speed <= v <= max_speed and |omega| <= max_turn_rate. Within
  the limits q moves as a single integrator does: q' = kappa(q, theta).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped
from curvetrack.fields.planar import ParameterizedFieldLaw
from pydantic import model_validator

from curvetrack.params import Int, NonNegativeFloat, Params, PositiveFloat

__all__ = ["ClosedLoopPlant", "PlanarDynamics", "SingleIntegrator", "DoubleIntegrator", "Unicycle", "make_dynamics",
           "Integrator", "PlantIntegration", "UnicycleLimits"]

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


class UnicycleLimits(Params):
    """A unicycle's commands and its mapping: ``max_speed`` [m/s], ``min_speed`` [m/s] (> 0: a
    fixed-wing aircraft, which cannot stop), ``max_turn_rate`` [rad/s] and ``look_ahead`` l [m],
    the point ahead whose velocity the law sets (module docstring)."""

    max_speed: PositiveFloat = 1.0
    min_speed: NonNegativeFloat = 0.0
    max_turn_rate: PositiveFloat = 4.0
    look_ahead: PositiveFloat = 0.05

    @model_validator(mode="after")
    def _ordered(self):
        if not self.min_speed < self.max_speed:
            raise ValueError(f"min_speed: {self.min_speed:g} m/s must be less than max_speed = {self.max_speed:g} m/s")
        return self


class PlanarDynamics(UnicycleLimits):
    """Which closed-loop model: ``"single"`` (4.10) or ``"double"`` (5.12) integrators or
    ``"unicycle"``, the double integrator's velocity gain ``kv`` k_v [1/s] (Sec. 5.2), and a
    unicycle's limits (:class:`UnicycleLimits`)."""

    dynamics: Literal["single", "double", "unicycle"] = "single"
    kv: PositiveFloat = 2.0

    def build(self, law: ParameterizedFieldLaw) -> "ClosedLoopPlant":
        return make_dynamics(self.dynamics, law, kv=self.kv, limits=UnicycleLimits.pick(self))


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

    def rest(self, states: np.ndarray, which: np.ndarray) -> np.ndarray:
        """``states`` with the robots ``which`` (N,) bool at rest (a double integrator's velocity
        zeroed; nothing else has one)."""
        return states

    def velocity_of(self, states: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """The robots' velocities (N, 2) at ``states`` under ``theta``."""
        return self.commanded_velocity(states, self.command(states, theta))

    def commanded_velocity(self, states: np.ndarray, command: np.ndarray) -> np.ndarray:
        """The robots' velocities (N, 2) at ``states`` with ``command`` held (the velocity itself)."""
        return np.asarray(command, dtype=float)

    def controls(self, states: np.ndarray, command: np.ndarray) -> np.ndarray | None:
        """The commands the robot really takes, where they differ from ``command`` (a unicycle's
        (v, omega)); None."""
        return None

    def filter_inputs(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """What the safety filter is given: the points it keeps apart (N, 2) and their velocities
        (double integrators) or None."""
        return states[:, :2], None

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

    def rest(self, states, which):
        states = np.array(states, dtype=float)
        states[which, 2:4] = 0.0
        return states

    def commanded_velocity(self, states, command):
        return np.asarray(states, dtype=float)[:, 2:4]

    def filter_inputs(self, states):
        return states[:, :2], states[:, 2:4]


@dataclass(frozen=True)
class Unicycle(_PlanarBase):
    """A unicycle (module docstring): state [x, y, psi], commands (v, omega) within ``limits``.
    Its command for the safety filter is the velocity of the point ahead, kappa(q, theta) (N, 2);
    :meth:`hold` realises a filtered one through the same mapping and limits."""

    limits: UnicycleLimits = UnicycleLimits()
    name = "unicycle"
    state_dim = 3
    command_kind = "velocity"

    def _point_sx(self, state):
        l = self.limits.look_ahead  # noqa: E741
        return ca.vertcat(state[0] + l * ca.cos(state[2]), state[1] + l * ca.sin(state[2]))

    def _controls_sx(self, state, point_velocity):
        """(v, omega) realising ``point_velocity`` at the point ahead, within the limits."""
        c, s = ca.cos(state[2]), ca.sin(state[2])
        limits = self.limits
        v = c * point_velocity[0] + s * point_velocity[1]
        omega = (-s * point_velocity[0] + c * point_velocity[1]) / limits.look_ahead
        v = ca.fmin(ca.fmax(v, limits.min_speed), limits.max_speed)
        omega = ca.fmin(ca.fmax(omega, -limits.max_turn_rate), limits.max_turn_rate)
        return v, omega

    def f_sx(self, state, theta):
        v, omega = self._controls_sx(state, self.law.kappa_sx(self._point_sx(state), theta))
        return ca.vertcat(v * ca.cos(state[2]), v * ca.sin(state[2]), omega)

    def _functions(self) -> dict:
        if "point" not in self._steppers:
            state, theta, u = ca.SX.sym("x", 3), ca.SX.sym("theta", 2), ca.SX.sym("u", 2)
            point = self._point_sx(state)
            self._steppers["point"] = Mapped(ca.Function("point", [state], [point]))
            self._steppers["kappa"] = Mapped(ca.Function("kappa", [state, theta], [self.law.kappa_sx(point, theta)]))
            self._steppers["controls"] = Mapped(ca.Function("controls", [state, u],
                                                            [ca.vertcat(*self._controls_sx(state, u))]))
        return self._steppers

    def point(self, states: np.ndarray) -> np.ndarray:
        """The points ahead q (N, 2) whose velocity the law sets."""
        return self._functions()["point"](np.asarray(states, dtype=float))[0]

    def command(self, states, theta) -> np.ndarray:
        """The law's velocity at the points ahead, kappa(q, theta) (N, 2): the filter's command."""
        states = np.asarray(states, dtype=float)
        theta = np.broadcast_to(np.asarray(theta, dtype=float), (states.shape[0], 2))
        return self._functions()["kappa"](states, theta)[0]

    def controls(self, states: np.ndarray, point_velocity: np.ndarray) -> np.ndarray:
        """(v, omega) (N, 2) realising ``point_velocity`` (N, 2) at the points ahead, within the limits."""
        return self._functions()["controls"](np.asarray(states, dtype=float), np.asarray(point_velocity, dtype=float))[0]

    def hold(self, states, command, h: float) -> np.ndarray:
        """The states after h [s] with the (v, omega) that realise the point velocity ``command``
        held: exact (an arc of radius v / omega, or a straight line)."""
        states = np.asarray(states, dtype=float)
        v, omega = self.controls(states, command).T
        psi = states[:, 2]
        turning = np.abs(omega) > 1e-12
        safe = np.where(turning, omega, 1.0)
        dx = np.where(turning, v / safe * (np.sin(psi + omega * h) - np.sin(psi)), v * h * np.cos(psi))
        dy = np.where(turning, -v / safe * (np.cos(psi + omega * h) - np.cos(psi)), v * h * np.sin(psi))
        return np.column_stack([states[:, 0] + dx, states[:, 1] + dy, psi + omega * h])

    def commanded_velocity(self, states, command):
        states = np.asarray(states, dtype=float)
        v = self.controls(states, command)[:, 0]
        return v[:, None] * np.column_stack([np.cos(states[:, 2]), np.sin(states[:, 2])])

    def filter_inputs(self, states):
        return self.point(states), None

    def initial_state(self, positions: np.ndarray, headings=None) -> np.ndarray:
        """States (N, 3) at ``positions`` (N, 2) facing ``headings`` (N,) [rad] (default 0)."""
        positions = np.asarray(positions, dtype=float)
        out = np.zeros((positions.shape[0], 3))
        out[:, :2] = positions
        if headings is not None:
            out[:, 2] = headings
        return out


def make_dynamics(kind: str, law: ParameterizedFieldLaw, kv: float = PlanarDynamics.model_fields["kv"].default,
                  limits: UnicycleLimits = UnicycleLimits()):
    if kind == "single":
        return SingleIntegrator(law)
    if kind == "double":
        return DoubleIntegrator(law, kv=kv)
    if kind == "unicycle":
        return Unicycle(law, limits=limits)
    raise ValueError(f"unknown dynamics {kind!r}")
