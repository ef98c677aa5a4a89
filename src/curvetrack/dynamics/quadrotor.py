"""The quadrotor (2.1) with Table 5.1 parameters, "+" rotor layout and rotor saturation.

    xi' = v,   m v' = -m g e3 + R e3 T + b,   R' = R S(omega),   I omega' = tau - omega x I omega

(the rigid-body Euler equation; the text of (2.1) prints "+ omega x I omega", while the
controller's inversion (3.60) tau = I omega'_d + omega x I omega is the Newton-Euler form used
here). Inputs: total thrust T [N] and body torques tau [N m]. Each rotor force is clipped to
[0, f_max] and the applied T, tau are recomputed from the clipped forces.

State is a :class:`QuadState` of arrays with a leading vehicles axis; one fixed RK4 step
advances all vehicles at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = [
    "QuadrotorParams",
    "QuadState",
    "hover_state",
    "skew",
    "rotation_from_euler",
    "euler_from_rotation",
    "mixer",
    "rotor_forces",
    "apply_rotor_limits",
    "Quadrotor",
]


@dataclass(frozen=True)
class QuadrotorParams:
    """Table 5.1 (Raffo, 2011) and the input limits of Table 5.2."""

    mass: float = 2.24  # kg
    arm: float = 0.332  # m, rotor to centre of gravity
    thrust_coefficient: float = 9.5e-6  # b [N s^2]
    drag_coefficient: float = 1.7e-7  # k_tau [N m s^2]
    max_rotor_force: float = 12.2  # N
    gravity: float = 9.81  # m/s^2
    inertia: tuple[float, float, float] = (0.0363, 0.0363, 0.0615)  # kg m^2 (diagonal)
    thrust_limits: tuple[float, float] = (0.01, 48.0)  # N (Table 5.2)
    torque_limits: tuple[float, float, float] = (4.0, 4.0, 0.425)  # N m, symmetric (Table 5.2)

    @property
    def yaw_factor(self) -> float:
        """k_tau / b [m]: yaw torque per newton of rotor force."""
        return self.drag_coefficient / self.thrust_coefficient

    @property
    def inertia_matrix(self) -> np.ndarray:
        return np.diag(self.inertia)

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float = 1.0) -> "QuadrotorParams":
        """The same vehicle with mass and inertia multiplied (plant mismatch, Sec. 5.1.2)."""
        return replace(self, mass=self.mass * mass_scale, inertia=tuple(float(v) * inertia_scale for v in self.inertia))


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
    """The rotor forces (N, 4) that produce ``thrust`` (N,) and ``torque`` (N, 3)."""
    wrench = np.column_stack([thrust, torque])
    return np.linalg.solve(mixer(params), wrench.T).T


def apply_rotor_limits(thrust: np.ndarray, torque: np.ndarray, params: QuadrotorParams):
    """Clip each rotor force to [0, f_max]; return the applied (thrust (N,), torque (N, 3), forces (N, 4))."""
    forces = np.clip(rotor_forces(thrust, torque, params), 0.0, params.max_rotor_force)
    wrench = forces @ mixer(params).T
    return wrench[:, 0], wrench[:, 1:], forces


@dataclass
class Quadrotor:
    """The plant: (2.1) integrated by fixed-step RK4; ``params`` are the true vehicle's.

    ``orthonormalize``: after each step R is pulled back onto SO(3) by one Newton step of the
    polar decomposition, R <- R (3 I - R^T R) / 2 (RK4 alone drifts by ~1e-12 per step).
    """

    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    orthonormalize: bool = True

    def __post_init__(self):
        self._inertia = np.asarray(self.params.inertia, dtype=float)
        self._inverse_inertia = 1.0 / self._inertia

    def derivatives(self, state: QuadState, thrust: np.ndarray, torque: np.ndarray, force: np.ndarray):
        """(xi', v', R', omega') for applied ``thrust`` (N,), ``torque`` (N, 3), disturbance ``force`` (N, 3) or (3,)."""
        m, g = self.params.mass, self.params.gravity
        acceleration = state.rotation[:, :, 2] * (thrust / m)[:, None] + force / m
        acceleration[:, 2] -= g
        rotation_rate = state.rotation @ skew(state.omega)
        momentum = state.omega * self._inertia
        omega_rate = (torque - np.cross(state.omega, momentum)) * self._inverse_inertia
        return state.velocity, acceleration, rotation_rate, omega_rate

    def step(self, state: QuadState, thrust: np.ndarray, torque: np.ndarray, force_at, t: float, dt: float) -> QuadState:
        """One RK4 step of ``dt`` [s] from time ``t`` with inputs held; ``force_at(t)`` is the
        disturbance force (3,) or (N, 3) [N] at time t. Inputs are applied as given (limit them
        first with :func:`apply_rotor_limits`)."""

        def shifted(base: QuadState, slope, h: float) -> QuadState:
            return QuadState(
                base.position + h * slope[0],
                base.velocity + h * slope[1],
                base.rotation + h * slope[2],
                base.omega + h * slope[3],
            )

        k1 = self.derivatives(state, thrust, torque, force_at(t))
        k2 = self.derivatives(shifted(state, k1, dt / 2), thrust, torque, force_at(t + dt / 2))
        k3 = self.derivatives(shifted(state, k2, dt / 2), thrust, torque, force_at(t + dt / 2))
        k4 = self.derivatives(shifted(state, k3, dt), thrust, torque, force_at(t + dt))
        slope = tuple((a + 2 * b + 2 * c + d) / 6 for a, b, c, d in zip(k1, k2, k3, k4))
        new = shifted(state, slope, dt)
        if self.orthonormalize:
            r = new.rotation
            new.rotation = 0.5 * r @ (3 * np.eye(3) - np.swapaxes(r, -1, -2) @ r)
        return new
