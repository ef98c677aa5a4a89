"""Robust integral backstepping for the quadrotor (Sec. 3.3), all six steps with yaw.

The text's equations (3.37)-(3.42) and (3.59) were damaged by the PDF extraction; this module
re-derives them from the construction (each step's Lyapunov function), in the text's notation:

    E1 = xi - xi_r                                  (3.16)
    z1 = xi' - phi1,  phi1 = xi_r' - k1 E1           (3.21), so E1' = -k1 E1 + z1
    X' = z1                                          (integral of step 2)
    phi2 = m (g e3 + xi_r'' - k1 E1' - E1 - k2 z1 - kX X) + gamma        (3.28)
    z2 = R e3 T - phi2
    phi3 = phi2' - z1 / m - k3 z2                    (3.34), so z2' = -z1/m - k3 z2 + z3
    z3 = R e3 T' + R S(w) e3 T - phi3
    R A [p', q', T'']^T = phi3' - 2 R S(w) e3 T' - R S(w)^2 e3 T - z2 - k4 z3,
        A = [[0, T, 0], [-T, 0, 0], [0, 0, 1]]     (3.38), (3.42), so z3' = -z2 - k4 z3
    E_psi = psi - psi_r,  z4 = psi' - psi_r' + k5 E_psi,  X_psi' = z4      (3.45)-(3.52)
    phi6 = psi_r'' - k5 E_psi' - k6 z4 - E_psi - k_Xpsi X_psi              (3.55)
    r'_d from psi'' = phi6 via (3.57); tau = I w'_d + w x I w              (3.58), (3.60)

with V4' = -E1'k1E1 - z1'k2z1 - z2'k3z2 - z3'k4z3 + z1'(b + gamma)/m (3.43). gamma =
-zeta tanh(varsigma z1) (3.66) when ``robust``. The derivatives phi2', phi2'' need xi'', xi''':
the controller does not know b, so it takes them from the nominal model and the measured
state (Remark 3.2): xi'' = -g e3 + R e3 T / m, xi''' = (R S(w) e3 T + R e3 T') / m. T and T'
are controller states (a dynamic extension, (3.61)); T'' is the step-4 output. Everything
carries a leading vehicles axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from curvetrack.dynamics.quadrotor import QuadrotorParams, QuadState, euler_from_rotation

__all__ = ["GAINS_5_1", "GAINS_5_4", "BacksteppingGains", "ReferenceJet", "ControllerState", "ControlOutput", "IntegralBackstepping", "wrap_angle"]

E3 = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of Sec. 3.3; defaults are (5.1) (the figure-eight of Sec. 5.1.1).

    ``zeta`` [N] is the magnitude and ``varsigma`` [s/m] the slope of gamma (3.66) (SPEC.md:
    (5.1)/(5.4) print both symbols as zeta).
    """

    k1: tuple[float, float, float] = (3.0, 3.0, 4.6)
    k2: tuple[float, float, float] = (5.0, 5.0, 5.0)
    k_xi: tuple[float, float, float] = (10.0, 10.0, 10.0)
    k3: tuple[float, float, float] = (6.0, 6.0, 6.0)
    k4: tuple[float, float, float] = (10.0, 10.0, 10.0)
    k5: float = 10.0
    k6: float = 6.0
    k_psi: float = 20.0
    zeta: float = 4.5
    varsigma: float = 20.0
    robust: bool = True


GAINS_5_1 = BacksteppingGains()
GAINS_5_4 = BacksteppingGains(
    k1=(3.0, 2.0, 4.5), k2=(5.0, 5.0, 5.0), k_xi=(25.0, 25.0, 25.0), k3=(5.0, 5.0, 5.0), k4=(35.0, 35.0, 35.0),
    k5=15.0, k6=60.0, k_psi=25.0, zeta=4.5, varsigma=20.0,
)


class ReferenceJet(NamedTuple):
    """The reference and its derivatives at one instant, for N vehicles.

    ``position`` ... ``snap`` (N, 3): xi_r and its 1st-4th time derivatives; ``yaw``,
    ``yaw_rate``, ``yaw_acceleration`` (N,).
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray
    yaw_acceleration: np.ndarray


@dataclass
class ControllerState:
    """Integral states ``x_xi`` (N, 3), ``x_psi`` (N,) and the thrust extension ``thrust``,
    ``thrust_rate`` (N,)."""

    x_xi: np.ndarray
    x_psi: np.ndarray
    thrust: np.ndarray
    thrust_rate: np.ndarray


class ControlOutput(NamedTuple):
    """One controller update: the thrust polynomial over the next period
    T(t0 + s) = thrust + thrust_rate s + thrust_acceleration s^2 / 2, and ``torque`` (N, 3),
    plus the errors (``position_error`` E1 (N, 3), ``yaw_error`` E_psi (N,), ``z1``, ``z2``, ``z3``
    (N, 3), ``z4`` (N,)); the controller integrates z1 and z4."""

    thrust: np.ndarray
    thrust_rate: np.ndarray
    thrust_acceleration: np.ndarray
    torque: np.ndarray
    position_error: np.ndarray
    yaw_error: np.ndarray
    z1: np.ndarray
    z4: np.ndarray
    z2: np.ndarray
    z3: np.ndarray


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """To (-pi, pi]."""
    return np.pi - np.mod(np.pi - angle, 2 * np.pi)


@dataclass
class IntegralBackstepping:
    """The controller of Sec. 3.3 for N vehicles; ``params`` are the nominal model it assumes."""

    gains: BacksteppingGains = field(default_factory=BacksteppingGains)
    params: QuadrotorParams = field(default_factory=QuadrotorParams)
    anti_windup: bool = True

    def initial_state(self, count: int) -> ControllerState:
        """Zero integrals, T = m g, T' = 0 (SPEC.md)."""
        return ControllerState(
            x_xi=np.zeros((count, 3)),
            x_psi=np.zeros(count),
            thrust=np.full(count, self.params.mass * self.params.gravity),
            thrust_rate=np.zeros(count),
        )

    def compute(self, state: QuadState, reference: ReferenceJet, memory: ControllerState,
                acceleration: np.ndarray | None = None, jerk: np.ndarray | None = None) -> ControlOutput:
        """The control law at one instant (no state change).

        ``acceleration``, ``jerk`` (N, 3): the vehicle's measured/estimated xi'' and xi''' (Remark
        3.2); when omitted they come from the nominal model, which does not know b.
        """
        g = self.gains
        m, grav = self.params.mass, self.params.gravity
        k1, k2, kx, k3, k4 = (np.asarray(v, dtype=float) for v in (g.k1, g.k2, g.k_xi, g.k3, g.k4))
        rotation, omega = state.rotation, state.omega
        thrust, thrust_rate = memory.thrust, memory.thrust_rate
        axis = rotation[:, :, 2]  # R e3
        s_e3 = np.cross(omega, E3)  # S(w) e3
        r_s_e3 = np.einsum("nij,nj->ni", rotation, s_e3)
        r_ss_e3 = np.einsum("nij,nj->ni", rotation, np.cross(omega, s_e3))

        # Nominal acceleration and jerk of the vehicle (Remark 3.2), and the E1 derivatives.
        if acceleration is None:
            acceleration = self.model_acceleration(state, memory)
        if jerk is None:
            jerk = self.model_jerk(state, memory)
        e0 = state.position - reference.position
        e1 = state.velocity - reference.velocity
        e2 = acceleration - reference.acceleration
        e3 = jerk - reference.jerk

        z1 = e1 + k1 * e0
        z1_dot = e2 + k1 * e1
        z1_ddot = e3 + k1 * e2

        if g.robust:
            tanh = np.tanh(g.varsigma * z1)
            sech2 = 1.0 - tanh**2
            gamma = -g.zeta * tanh
            gamma_dot = -g.zeta * g.varsigma * sech2 * z1_dot
            gamma_ddot = -g.zeta * g.varsigma * sech2 * (z1_ddot - 2.0 * g.varsigma * tanh * z1_dot**2)
        else:
            gamma = gamma_dot = gamma_ddot = np.zeros_like(z1)

        x_xi = memory.x_xi
        phi2 = m * (grav * E3 + reference.acceleration - k1 * e1 - e0 - k2 * z1 - kx * x_xi) + gamma
        phi2_dot = m * (reference.jerk - k1 * e2 - e1 - k2 * z1_dot - kx * z1) + gamma_dot
        phi2_ddot = m * (reference.snap - k1 * e3 - e2 - k2 * z1_ddot - kx * z1_dot) + gamma_ddot

        z2 = axis * thrust[:, None] - phi2
        z2_dot = m * jerk - phi2_dot
        phi3 = phi2_dot - z1 / m - k3 * z2
        z3 = m * jerk - phi3
        phi3_dot = phi2_ddot - z1_dot / m - k3 * z2_dot

        rhs = phi3_dot - 2.0 * r_s_e3 * thrust_rate[:, None] - r_ss_e3 * thrust[:, None] - z2 - k4 * z3
        body = np.einsum("nji,nj->ni", rotation, rhs)  # R^T rhs = A [p', q', T'']
        safe_thrust = np.maximum(thrust, 1e-6)
        p_dot = -body[:, 1] / safe_thrust
        q_dot = body[:, 0] / safe_thrust
        thrust_acceleration = body[:, 2]

        # Yaw, steps 5-6, and the map (3.57) from psi'' to r'.
        phi, theta, psi = euler_from_rotation(rotation).T
        sf, cf, st, ct = np.sin(phi), np.cos(phi), np.sin(theta), np.cos(theta)
        p, q, r = omega.T
        phi_rate = p + (sf * q + cf * r) * st / ct
        theta_rate = cf * q - sf * r
        psi_rate = (sf * q + cf * r) / ct
        yaw_error = wrap_angle(psi - reference.yaw)
        yaw_error_rate = psi_rate - reference.yaw_rate
        z4 = yaw_error_rate + g.k5 * yaw_error
        phi6 = reference.yaw_acceleration - g.k5 * yaw_error_rate - g.k6 * z4 - yaw_error - g.k_psi * memory.x_psi
        # psi'' = (sf q' + cf r') / ct + drift, drift from differentiating psi' = (sf q + cf r) / ct.
        drift = (cf * q - sf * r) * phi_rate / ct + (sf * q + cf * r) * st * theta_rate / ct**2
        r_dot = (ct * (phi6 - drift) - sf * q_dot) / cf

        inertia = np.asarray(self.params.inertia, dtype=float)
        omega_dot = np.column_stack([p_dot, q_dot, r_dot])
        torque = omega_dot * inertia + np.cross(omega, omega * inertia)  # (3.60)
        limits = np.asarray(self.params.torque_limits, dtype=float)
        yaw_saturated = np.abs(torque[:, 2]) > limits[2]
        torque = np.clip(torque, -limits, limits)  # Table 5.2
        if self.anti_windup:
            z4 = np.where(yaw_saturated, 0.0, z4)
        return ControlOutput(thrust, thrust_rate, thrust_acceleration, torque, e0, yaw_error, z1, z4, z2, z3)

    def model_acceleration(self, state: QuadState, memory: ControllerState) -> np.ndarray:
        """xi'' of the nominal model with the controller's thrust: -g e3 + R e3 T / m."""
        return state.rotation[:, :, 2] * (memory.thrust / self.params.mass)[:, None] - self.params.gravity * E3

    def model_jerk(self, state: QuadState, memory: ControllerState) -> np.ndarray:
        """xi''' of the nominal model: (R S(w) e3 T + R e3 T') / m."""
        r_s_e3 = np.einsum("nij,nj->ni", state.rotation, np.cross(state.omega, E3))
        axis = state.rotation[:, :, 2]
        return (r_s_e3 * memory.thrust[:, None] + axis * memory.thrust_rate[:, None]) / self.params.mass

    def advance(self, memory: ControllerState, output: ControlOutput, dt: float) -> ControllerState:
        """Integrate the controller states over one period ``dt`` [s]: X' = z1, X_psi' = z4,
        T'' held. T is kept inside the Table 5.2 thrust limits (T' zeroed at a limit: no wind-up)."""
        low, high = self.params.thrust_limits
        thrust = memory.thrust + memory.thrust_rate * dt + 0.5 * output.thrust_acceleration * dt**2
        thrust_rate = memory.thrust_rate + output.thrust_acceleration * dt
        clipped = np.clip(thrust, low, high)
        thrust_rate = np.where(clipped != thrust, 0.0, thrust_rate)
        return ControllerState(
            x_xi=memory.x_xi + output.z1 * dt,
            x_psi=memory.x_psi + output.z4 * dt,
            thrust=clipped,
            thrust_rate=thrust_rate,
        )
