"""The quadrotor (2.1) with Table 5.1 parameters, "+" rotor layout and rotor saturation.

    xi' = v,   m v' = -m g e3 + R e3 T + b,   R' = R S(omega),   I omega' = tau - omega x I omega

(the rigid-body Euler equation; the text of (2.1) prints "+ omega x I omega", while the
controller's inversion (3.60) tau = I omega'_d + omega x I omega is the Newton-Euler form used
here: docs/explanation/readings.md). Inputs: total thrust T [N] and body torques tau [N m]. Each rotor force
is clipped to [0, f_max] and the applied T, tau are recomputed from the clipped forces.

The plant is written once, symbolically, for one vehicle (state ``x`` (18,) = position,
velocity, R row-major, omega): :func:`rigid_body` (2.1), :func:`rotor_limits`,
:func:`rk4_step` (RK4 and the pull back onto SO(3)) and, composed from them,
:meth:`Quadrotor.period_function` (one controller period: the thrust polynomial of the
controller's dynamic extension clipped to Table 5.2, the rotor limits and RK4 at each plant
step). The simulation evaluates these functions over all vehicles, mapped or compiled
(:mod:`curvetrack.codegen`); the NumPy conveniences here evaluate them mapped.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import casadi as ca
import numpy as np
from pydantic import model_validator

from curvetrack.codegen import Mapped, joint_cse
from curvetrack.params import Params, PositiveFloat, PositiveVector3

__all__ = [
    "STATE_SIZE",
    "QuadrotorParams",
    "QuadState",
    "PeriodResult",
    "hover_state",
    "skew",
    "rotation_from_euler",
    "euler_from_rotation",
    "mixer",
    "rotor_forces",
    "rigid_body",
    "rotor_limits",
    "rk4_step",
    "apply_rotor_limits",
    "Quadrotor",
]

STATE_SIZE = 18  # position (3), velocity (3), R row-major (9), omega (3)


class QuadrotorParams(Params):
    """Table 5.1 (Raffo, 2011) and the input limits of Table 5.2 (symmetric torque limits)."""

    mass: PositiveFloat = 2.24  # kg
    arm: PositiveFloat = 0.332  # m, rotor to centre of gravity
    thrust_coefficient: PositiveFloat = 9.5e-6  # b [N s^2]
    drag_coefficient: PositiveFloat = 1.7e-7  # k_tau [N m s^2]
    max_rotor_force: PositiveFloat = 12.2  # N
    gravity: PositiveFloat = 9.81  # m/s^2
    inertia: PositiveVector3 = (0.0363, 0.0363, 0.0615)  # kg m^2 (diagonal)
    thrust_limits: tuple[PositiveFloat, PositiveFloat] = (0.01, 48.0)  # N (Table 5.2)
    torque_limits: PositiveVector3 = (4.0, 4.0, 0.425)  # N m (Table 5.2)

    @model_validator(mode="after")
    def _ordered_thrust_limits(self):
        if not self.thrust_limits[0] < self.thrust_limits[1]:
            raise ValueError("thrust_limits: must be [minimum, maximum] with minimum < maximum")
        return self

    @property
    def yaw_factor(self) -> float:
        """k_tau / b [m]: yaw torque per newton of rotor force."""
        return self.drag_coefficient / self.thrust_coefficient

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> "QuadrotorParams":
        """The same vehicle with mass and inertia multiplied (plant mismatch, Sec. 5.1.2)."""
        return self.replace(mass=self.mass * mass_scale, inertia=tuple(float(v) * inertia_scale for v in self.inertia))


@dataclass
class QuadState:
    """``position`` (N, 3) [m], ``velocity`` (N, 3) [m/s] (inertial), ``rotation`` (N, 3, 3) body
    to inertial, ``omega`` (N, 3) [rad/s] body rates (p, q, r)."""

    position: np.ndarray
    velocity: np.ndarray
    rotation: np.ndarray
    omega: np.ndarray

    @property
    def count(self) -> int:
        return self.position.shape[0]

    def copy(self) -> "QuadState":
        return QuadState(self.position.copy(), self.velocity.copy(), self.rotation.copy(), self.omega.copy())

    def pack(self) -> np.ndarray:
        """The symbolic blocks' state rows (N, 18)."""
        n = self.count
        return np.ascontiguousarray(np.concatenate([self.position, self.velocity, self.rotation.reshape(n, 9),
                                                    self.omega], axis=1))

    @classmethod
    def unpack(cls, x: np.ndarray) -> "QuadState":
        """From state rows (N, 18) (copies)."""
        x = np.asarray(x, dtype=float).reshape(-1, STATE_SIZE)
        n = x.shape[0]
        return cls(x[:, 0:3].copy(), x[:, 3:6].copy(), x[:, 6:15].reshape(n, 3, 3).copy(), x[:, 15:18].copy())


def hover_state(positions: np.ndarray, yaw: np.ndarray | float = 0.0) -> QuadState:
    """Vehicles at rest, level, at ``positions`` (N, 3) [m] with heading ``yaw`` [rad] (scalar or (N,))."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(positions)
    yaw = np.broadcast_to(np.asarray(yaw, dtype=float), (n,))
    return QuadState(
        position=positions.copy(),
        velocity=np.zeros((n, 3)),
        rotation=rotation_from_euler(np.zeros(n), np.zeros(n), yaw),
        omega=np.zeros((n, 3)),
    )


def skew(w: np.ndarray) -> np.ndarray:
    """S(w) (N, 3, 3) with S(w) x = w x x."""
    s = np.zeros(w.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -w[..., 2], w[..., 1]
    s[..., 1, 0], s[..., 1, 2] = w[..., 2], -w[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -w[..., 1], w[..., 0]
    return s


def rotation_from_euler(phi, theta, psi) -> np.ndarray:
    """R_I (Sec. 2.2): Z(psi) Y(theta) X(phi), body to inertial; (N,) angles -> (N, 3, 3)."""
    cf, sf, ct, st, cp, sp = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    return np.stack(
        [
            np.stack([cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf], axis=-1),
            np.stack([sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf], axis=-1),
            np.stack([-st, ct * sf, ct * cf], axis=-1),
        ],
        axis=-2,
    )


def euler_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """(phi, theta, psi) (N, 3) of R_I, theta in [-pi/2, pi/2]."""
    phi = np.arctan2(rotation[..., 2, 1], rotation[..., 2, 2])
    theta = -np.arcsin(np.clip(rotation[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(rotation[..., 1, 0], rotation[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def mixer(params: QuadrotorParams) -> np.ndarray:
    """(T, tau_phi, tau_theta, tau_psi) = A f for rotor forces f (4,) in the "+" layout.

    Rotor 1 on +x, 2 on +y, 3 on -x, 4 on -y (body frame); 1 and 3 spin one way, 2 and 4 the
    other, so the reaction torques are +-(k_tau/b) f.
    """
    l, c = params.arm, params.yaw_factor
    return np.array(
        [
            [1.0, 1.0, 1.0, 1.0],
            [0.0, l, 0.0, -l],  # r x F about x: a rotor on +y lifts the left side
            [-l, 0.0, l, 0.0],  # about y: a rotor on +x pitches the nose up -> negative
            [c, -c, c, -c],
        ]
    )


def rotor_forces(thrust: np.ndarray, torque: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """The rotor forces (N, 4) that produce ``thrust`` (N,) and ``torque`` (N, 3) (no limits)."""
    wrench = np.column_stack([thrust, torque])
    return np.linalg.solve(mixer(params), wrench.T).T


# -- the symbolic plant, one vehicle -------------------------------------------------------------


def _skew_sx(w):
    return ca.vertcat(ca.horzcat(0, -w[2], w[1]), ca.horzcat(w[2], 0, -w[0]), ca.horzcat(-w[1], w[0], 0))


def rigid_body(params: QuadrotorParams, x, thrust, torque, force):
    """(2.1): x' (18,) for the state ``x`` (18,), applied ``thrust``, ``torque`` (3,) and the
    external ``force`` b (3,) [N] in the inertial frame."""
    m, g = params.mass, params.gravity
    inertia = np.asarray(params.inertia, dtype=float)
    rotation = ca.reshape(x[6:15], 3, 3).T
    omega = x[15:18]
    acceleration = rotation[:, 2] * (thrust / m) + force / m - ca.vertcat(0, 0, g)
    rotation_rate = ca.mtimes(rotation, _skew_sx(omega))
    momentum = omega * inertia
    omega_rate = (torque - ca.cross(omega, momentum)) / inertia
    return ca.vertcat(x[3:6], acceleration, ca.reshape(rotation_rate.T, 9, 1), omega_rate)


def rotor_limits(params: QuadrotorParams, thrust, torque):
    """Each rotor force clipped to [0, f_max]: (applied wrench (4,) = [T, tau], the clipped
    forces (4,), 1 if a rotor is at a limit else 0)."""
    A = mixer(params)
    forces = ca.mtimes(ca.DM(np.linalg.inv(A)), ca.vertcat(thrust, torque))
    forces = ca.fmin(ca.fmax(forces, 0.0), params.max_rotor_force)
    saturated = ca.mmax(ca.if_else((forces <= 0.0) + (forces >= params.max_rotor_force) > 0, 1, 0))
    return ca.mtimes(ca.DM(A), forces), forces, saturated


def rk4_step(params: QuadrotorParams, x, thrust, torque, forces, dt: float):
    """One RK4 step of ``dt`` [s] with the inputs held; ``forces`` = b at t, t + dt/2, t + dt.
    R is then pulled back onto SO(3) by one Newton step of the polar decomposition,
    R <- R (3 I - R^T R) / 2 (RK4 alone drifts by ~1e-12 per step)."""
    k1 = rigid_body(params, x, thrust, torque, forces[0])
    k2 = rigid_body(params, x + dt / 2 * k1, thrust, torque, forces[1])
    k3 = rigid_body(params, x + dt / 2 * k2, thrust, torque, forces[1])
    k4 = rigid_body(params, x + dt * k3, thrust, torque, forces[2])
    x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    r = ca.reshape(x[6:15], 3, 3).T
    r = 0.5 * ca.mtimes(r, 3 * ca.DM.eye(3) - ca.mtimes(r.T, r))
    return ca.vertcat(x[0:6], ca.reshape(r.T, 9, 1), x[15:18])


def all_finite(values):
    """1 if every entry of ``values`` is finite, else 0 (NaN and inf compare false)."""
    return ca.mmin(ca.fabs(values) < ca.inf)


class PeriodResult(NamedTuple):
    """One controller period of N vehicles (see :meth:`Quadrotor.period`)."""

    state: "QuadState"  # after the period
    positions: np.ndarray  # (steps, N, 3) after each plant step
    saturated: np.ndarray  # (N,) plant steps with a rotor at 0 or f_max
    thrust: np.ndarray  # (N,) applied at the first step (after the limits)
    torque: np.ndarray  # (N, 3)


@dataclass(frozen=True)
class Quadrotor:
    """The plant: the true vehicle's ``params`` and the symbolic functions of one vehicle."""

    params: QuadrotorParams = QuadrotorParams()

    def step_function(self, dt: float) -> ca.Function:
        """quad_step(x (18), wrench (4) applied as given, b (9) at t, t + dt/2, t + dt) -> x after dt."""
        x, wrench, b = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("wrench", 4), ca.SX.sym("b", 9)
        forces = [b[3 * i : 3 * i + 3] for i in range(3)]
        return ca.Function("quad_step", [x, wrench, b], [rk4_step(self.params, x, wrench[0], wrench[1:4], forces, dt)])

    def period_function(self, dt: float, steps: int) -> ca.Function:
        """quad_period(x (18), u (6) = [T, T', T'', tau], b (3 (2 steps + 1)) = b at t0 + i dt / 2)
        -> [x after ``steps`` plant steps (18), positions after each step (3 steps), plant steps
        with a rotor at a limit (1), the wrench applied at the first step (4), 1 if the
        position and R stayed finite (1)].

        The thrust follows T + T' s + T'' s^2 / 2 clipped to Table 5.2, the torques are held,
        and each step applies the rotor limits (Sec. 3.3, (3.61))."""
        params = self.params
        low, high = params.thrust_limits
        x = ca.SX.sym("x", STATE_SIZE)
        u = ca.SX.sym("u", 6)
        b = ca.SX.sym("b", 3 * (2 * steps + 1))
        state, positions, saturated, applied = x, [], 0, None
        for j in range(steps):
            s = j * dt
            thrust = ca.fmin(ca.fmax(u[0] + u[1] * s + 0.5 * u[2] * s * s, low), high)
            wrench, _, at_limit = rotor_limits(params, thrust, u[3:6])
            saturated += at_limit
            if applied is None:
                applied = wrench
            forces = [b[3 * i : 3 * i + 3] for i in (2 * j, 2 * j + 1, 2 * j + 2)]
            state = rk4_step(params, state, wrench[0], wrench[1:4], forces, dt)
            positions.append(state[0:3])
        finite = all_finite(ca.vertcat(state[0:3], state[6:15]))
        outputs = [state, ca.vertcat(*positions), saturated, applied, finite]
        return ca.Function("quad_period", [x, u, b], joint_cse(outputs))

    @cached_property
    def _limits(self) -> Mapped:
        thrust, torque = ca.SX.sym("T"), ca.SX.sym("tau", 3)
        wrench, forces, _ = rotor_limits(self.params, thrust, torque)
        return Mapped(ca.Function("rotor_limits", [thrust, torque], [wrench, forces]))

    def apply_rotor_limits(self, thrust: np.ndarray, torque: np.ndarray):
        """(applied thrust (N,), torque (N, 3), clipped rotor forces (N, 4)) for demanded ``thrust``
        (N,) and ``torque`` (N, 3): :func:`rotor_limits` over N vehicles."""
        wrench, forces = self._limits(np.reshape(thrust, (-1, 1)), np.reshape(torque, (-1, 3)))
        return wrench[:, 0], wrench[:, 1:4], forces

    def period(self, state: QuadState, thrust, thrust_rate, thrust_acceleration, torque, forces, dt: float,
               steps: int) -> PeriodResult:
        """:meth:`period_function` over N vehicles; ``forces`` (2 steps + 1, 3) [N], shared."""
        key = (float(dt), int(steps))
        cache = self.__dict__.setdefault("_periods", {})
        if key not in cache:
            cache[key] = Mapped(self.period_function(dt, steps))
        u = np.column_stack([thrust, thrust_rate, thrust_acceleration, torque])
        final, positions, saturated, applied, _ = cache[key](state.pack(), u, np.asarray(forces, dtype=float).ravel())
        n = state.count
        return PeriodResult(QuadState.unpack(final), positions.reshape(n, steps, 3).transpose(1, 0, 2),
                            np.rint(saturated[:, 0]).astype(int), applied[:, 0], applied[:, 1:4])


def apply_rotor_limits(thrust: np.ndarray, torque: np.ndarray, params: QuadrotorParams):
    """Clip each rotor force to [0, f_max]; return the applied (thrust (N,), torque (N, 3), forces (N, 4))."""
    return Quadrotor(params).apply_rotor_limits(thrust, torque)
