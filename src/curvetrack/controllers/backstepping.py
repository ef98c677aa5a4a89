"""Robust integral backstepping for the quadrotor (Sec. 3.3), all six steps with yaw.

The text's equations (3.37)-(3.42) and (3.59) were damaged by the PDF extraction; this module
re-derives them from the construction (each step's Lyapunov function), in the text's notation
(docs/explanation/readings.md):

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
-zeta tanh(varsigma z1) (3.66) when ``robust``. The derivatives phi2', phi2'' need xi'', xi''';
by default the controller does not know b and takes them from the nominal model and the
measured state (Remark 3.2): xi'' = -g e3 + R e3 T / m, xi''' = (R S(w) e3 T + R e3 T') / m.
T and T' are controller states (a dynamic extension, (3.61)); T'' is the step-4 output.

Written once, symbolically, for one vehicle: :meth:`IntegralBackstepping.law_function` (the six
steps) and :meth:`IntegralBackstepping.period_function` (the law, the fallback for a
non-finite output and the update of the controller's states over one period). The loops
evaluate them for all vehicles, mapped or compiled; :meth:`IntegralBackstepping.compute` is
the law over N vehicles in NumPy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal, NamedTuple

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped, joint_cse
from curvetrack.dynamics.quadrotor import (
    STATE_SIZE,
    QuadrotorParams,
    QuadState,
    all_finite,
)
from curvetrack.params import Params, PositiveFloat, PositiveVector3, StrictBool

__all__ = ["GAINS_5_1", "GAINS_5_4", "BacksteppingGains", "ReferenceJet", "ControllerState", "ControlOutput",
           "IntegralBackstepping", "BacksteppingStepper", "wrap_angle", "REFERENCE_SIZE", "MEMORY_SIZE"]

REFERENCE_SIZE = 18  # xi_r and its 1st-4th derivatives (15), psi_r, psi_r', psi_r''
MEMORY_SIZE = 6  # X_xi (3), X_psi, T, T'
E3 = ca.DM([0.0, 0.0, 1.0])


class BacksteppingGains(Params):
    """Gains and options of Sec. 3.3; the gains' defaults are (5.1) (the figure-eight, Sec. 5.1.1).

    ``zeta`` [N] is the magnitude and ``varsigma`` [s/m] the slope of gamma (3.66) ((5.1)/(5.4)
    print both symbols as zeta: docs/explanation/readings.md). ``robust``: add gamma. ``acceleration``: where
    the controller's xi'' and xi''' come from -- ``"model"`` (the nominal model and the measured
    states; b unknown) or ``"measured"`` (Remark 3.2: accelerations measured and the jerk
    estimated, so they include the external force b). ``anti_windup`` (not in the text): the yaw
    integral X_psi is not integrated while the yaw torque is saturated.
    """

    robust: StrictBool = True
    k1: PositiveVector3 = (3.0, 3.0, 4.6)
    k2: PositiveVector3 = (5.0, 5.0, 5.0)
    k_xi: PositiveVector3 = (10.0, 10.0, 10.0)
    k3: PositiveVector3 = (6.0, 6.0, 6.0)
    k4: PositiveVector3 = (10.0, 10.0, 10.0)
    k5: PositiveFloat = 10.0
    k6: PositiveFloat = 6.0
    k_psi: PositiveFloat = 20.0
    zeta: PositiveFloat = 4.5
    varsigma: PositiveFloat = 20.0
    acceleration: Literal["model", "measured"] = "model"
    anti_windup: StrictBool = True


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

    def rows(self) -> np.ndarray:
        """The symbolic blocks' reference rows (N, 18)."""
        return np.column_stack([self.position, self.velocity, self.acceleration, self.jerk, self.snap,
                                self.yaw, self.yaw_rate, self.yaw_acceleration])

    @classmethod
    def from_rows(cls, rows: np.ndarray) -> "ReferenceJet":
        rows = np.asarray(rows, dtype=float).reshape(-1, REFERENCE_SIZE)
        return cls(*(rows[:, 3 * i : 3 * i + 3] for i in range(5)), rows[:, 15], rows[:, 16], rows[:, 17])


@dataclass
class ControllerState:
    """Integral states ``x_xi`` (N, 3), ``x_psi`` (N,) and the thrust extension ``thrust``,
    ``thrust_rate`` (N,)."""

    x_xi: np.ndarray
    x_psi: np.ndarray
    thrust: np.ndarray
    thrust_rate: np.ndarray

    def pack(self) -> np.ndarray:
        """Rows (N, 6) = [X_xi, X_psi, T, T']."""
        return np.ascontiguousarray(np.column_stack([self.x_xi, self.x_psi, self.thrust, self.thrust_rate]))

    @classmethod
    def unpack(cls, rows: np.ndarray) -> "ControllerState":
        rows = np.asarray(rows, dtype=float).reshape(-1, MEMORY_SIZE)
        return cls(rows[:, 0:3].copy(), rows[:, 3].copy(), rows[:, 4].copy(), rows[:, 5].copy())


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


def wrap_angle(angle):
    """To (-pi, pi]: pi - mod(pi - a, 2 pi) with a floor modulo (NumPy arrays or CasADi SX)."""
    floor = ca.floor if isinstance(angle, (ca.SX, ca.MX)) else np.floor
    folded = np.pi - angle
    return np.pi - (folded - 2 * np.pi * floor(folded / (2 * np.pi)))


@dataclass(frozen=True)
class IntegralBackstepping:
    """The controller of Sec. 3.3 (``gains`` with its options); ``params`` is the nominal model it
    assumes."""

    gains: BacksteppingGains = GAINS_5_1
    params: QuadrotorParams = QuadrotorParams()

    # -- the symbolic law, one vehicle --------------------------------------------------------
    def model_derivatives(self, x, memory):
        """xi'' and xi''' of the nominal model with the controller's thrust (b unknown):
        -g e3 + R e3 T / m and (R S(w) e3 T + R e3 T') / m."""
        m, g = self.params.mass, self.params.gravity
        rotation, omega = ca.reshape(x[6:15], 3, 3).T, x[15:18]
        thrust, thrust_rate = memory[4], memory[5]
        axis = rotation[:, 2]
        r_s_e3 = ca.mtimes(rotation, ca.cross(omega, E3))
        return axis * (thrust / m) - g * E3, (r_s_e3 * thrust + axis * thrust_rate) / m

    def law(self, x, ref, memory, acceleration, jerk):
        """The six steps at one instant: [T'', torque (3), z1 (3), z4, E1 (3), E_psi, z2 (3), z3 (3)]
        for the state ``x`` (18), reference ``ref`` (18), controller states ``memory`` (6) and the
        vehicle's xi'', xi''' as the controller knows them."""
        g, params = self.gains, self.params
        omega, rotation = x[15:18], ca.reshape(x[6:15], 3, 3).T
        p_dot, q_dot, thrust_acceleration, z1, e0, z2, z3 = self._translation(x, ref, memory, acceleration, jerk)
        r_dot, z4, yaw_error = self._yaw(rotation, omega, ref, memory[3], q_dot)
        inertia = ca.DM(list(params.inertia))
        omega_dot = ca.vertcat(p_dot, q_dot, r_dot)
        torque = omega_dot * inertia + ca.cross(omega, omega * inertia)  # (3.60)
        limits = ca.DM(list(params.torque_limits))
        yaw_saturated = ca.fabs(torque[2]) > limits[2]
        torque = ca.fmin(ca.fmax(torque, -limits), limits)  # Table 5.2
        if g.anti_windup:
            z4 = ca.if_else(yaw_saturated, 0.0, z4)
        return ca.vertcat(thrust_acceleration, torque, z1, z4, e0, yaw_error, z2, z3)

    def _translation(self, x, ref, memory, acceleration, jerk):
        """Steps 1-4 (position, velocity, thrust direction and its rate), with the robust term
        (3.66): p', q', T'' and z1, E1, z2, z3."""
        g, params = self.gains, self.params
        m, grav = params.mass, params.gravity
        k1, k2, kx, k3, k4 = (ca.DM(list(v)) for v in (g.k1, g.k2, g.k_xi, g.k3, g.k4))
        position, velocity, omega = x[0:3], x[3:6], x[15:18]
        rotation = ca.reshape(x[6:15], 3, 3).T
        r_pos, r_vel, r_acc, r_jerk, r_snap = (ref[3 * i : 3 * i + 3] for i in range(5))
        x_xi, thrust, thrust_rate = memory[0:3], memory[4], memory[5]
        axis = rotation[:, 2]  # R e3
        s_e3 = ca.cross(omega, E3)  # S(w) e3
        r_s_e3 = ca.mtimes(rotation, s_e3)
        r_ss_e3 = ca.mtimes(rotation, ca.cross(omega, s_e3))
        e0, e1 = position - r_pos, velocity - r_vel
        e2, e3 = acceleration - r_acc, jerk - r_jerk
        z1 = e1 + k1 * e0
        z1_dot = e2 + k1 * e1
        z1_ddot = e3 + k1 * e2
        if g.robust:
            tanh = ca.tanh(g.varsigma * z1)
            sech2 = 1.0 - tanh**2
            gamma = -g.zeta * tanh
            gamma_dot = -g.zeta * g.varsigma * sech2 * z1_dot
            gamma_ddot = -g.zeta * g.varsigma * sech2 * (z1_ddot - 2.0 * g.varsigma * tanh * z1_dot**2)
        else:
            gamma = gamma_dot = gamma_ddot = ca.DM.zeros(3)
        phi2 = m * (grav * E3 + r_acc - k1 * e1 - e0 - k2 * z1 - kx * x_xi) + gamma
        phi2_dot = m * (r_jerk - k1 * e2 - e1 - k2 * z1_dot - kx * z1) + gamma_dot
        phi2_ddot = m * (r_snap - k1 * e3 - e2 - k2 * z1_ddot - kx * z1_dot) + gamma_ddot
        z2 = axis * thrust - phi2
        z2_dot = m * jerk - phi2_dot
        phi3 = phi2_dot - z1 / m - k3 * z2
        z3 = m * jerk - phi3
        phi3_dot = phi2_ddot - z1_dot / m - k3 * z2_dot
        rhs = phi3_dot - 2.0 * r_s_e3 * thrust_rate - r_ss_e3 * thrust - z2 - k4 * z3
        body = ca.mtimes(rotation.T, rhs)  # R^T rhs = A [p', q', T'']
        safe_thrust = ca.fmax(thrust, 1e-6)
        return -body[1] / safe_thrust, body[0] / safe_thrust, body[2], z1, e0, z2, z3

    def _yaw(self, rotation, omega, ref, x_psi, q_dot):
        """Yaw, steps 5-6, and the map (3.57) from psi'' to r': (r', z4, the yaw error)."""
        g = self.gains
        yaw, yaw_rate, yaw_acc = ref[15], ref[16], ref[17]
        phi = ca.atan2(rotation[2, 1], rotation[2, 2])
        theta = -ca.asin(ca.fmin(ca.fmax(rotation[2, 0], -1.0), 1.0))
        psi = ca.atan2(rotation[1, 0], rotation[0, 0])
        sf, cf, st, ct = ca.sin(phi), ca.cos(phi), ca.sin(theta), ca.cos(theta)
        p, q, r = omega[0], omega[1], omega[2]
        phi_rate = p + (sf * q + cf * r) * st / ct
        theta_rate = cf * q - sf * r
        psi_rate = (sf * q + cf * r) / ct
        yaw_error = wrap_angle(psi - yaw)
        yaw_error_rate = psi_rate - yaw_rate
        z4 = yaw_error_rate + g.k5 * yaw_error
        phi6 = yaw_acc - g.k5 * yaw_error_rate - g.k6 * z4 - yaw_error - g.k_psi * x_psi
        # psi'' = (sf q' + cf r') / ct + drift, drift from differentiating psi' = (sf q + cf r) / ct.
        drift = (cf * q - sf * r) * phi_rate / ct + (sf * q + cf * r) * st * theta_rate / ct**2
        return (ct * (phi6 - drift) - sf * q_dot) / cf, z4, yaw_error

    def law_function(self) -> ca.Function:
        """backstepping(x (18), ref (18), memory (6), xi'' (3), xi''' (3)) -> :meth:`law` (18)."""
        x, ref, memory = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("ref", REFERENCE_SIZE), ca.SX.sym("mem", MEMORY_SIZE)
        acceleration, jerk = ca.SX.sym("acc", 3), ca.SX.sym("jerk", 3)
        out = self.law(x, ref, memory, acceleration, jerk)
        return ca.Function("backstepping", [x, ref, memory, acceleration, jerk], [ca.cse(out)])

    def period_function(self, dt: float) -> ca.Function:
        """control_period(x (18), ref (18), memory (6), est (6)) -> [u (6) = [T, T', T'', tau] for the
        plant over the period, the controller states after it (6), 1 if the output was not finite].

        ``est`` is what the vehicle's xi'', xi''' differ from the nominal model's ((b, b') / m
        for the "measured" reading, zeros for "model"). A non-finite output never reaches the
        vehicle: zero torque, the thrust held (T', T'' zero), nothing integrated. Then X' = z1,
        X_psi' = z4 and T'' held over ``dt``; T is kept inside the Table 5.2 thrust limits (T'
        zeroed at a limit: no wind-up)."""
        x, ref, memory = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("ref", REFERENCE_SIZE), ca.SX.sym("mem", MEMORY_SIZE)
        est = ca.SX.sym("est", 6)
        acceleration, jerk = self.model_derivatives(x, memory)
        out = self.law(x, ref, memory, acceleration + est[0:3], jerk + est[3:6])
        finite = all_finite(out[0:4])
        thrust_acceleration = ca.if_else(finite, out[0], 0.0)
        torque = ca.if_else(finite, out[1:4], ca.DM.zeros(3))
        z1, z4 = ca.if_else(finite, out[4:7], ca.DM.zeros(3)), ca.if_else(finite, out[7], 0.0)
        thrust, thrust_rate = memory[4], memory[5]
        u = ca.vertcat(thrust, ca.if_else(finite, thrust_rate, 0.0), thrust_acceleration, torque)
        low, high = self.params.thrust_limits
        next_thrust = thrust + thrust_rate * dt + 0.5 * thrust_acceleration * dt**2
        next_rate = thrust_rate + thrust_acceleration * dt
        clipped = ca.fmin(ca.fmax(next_thrust, low), high)
        next_rate = ca.if_else((next_thrust < low) + (next_thrust > high) > 0, 0.0, next_rate)
        following = ca.vertcat(memory[0:3] + z1 * dt, memory[3] + z4 * dt, clipped, next_rate)
        return ca.Function("control_period", [x, ref, memory, est], joint_cse([u, following, 1 - finite]))

    # -- NumPy conveniences: the symbolic functions over N vehicles ------------------------------
    def initial_state(self, count: int) -> ControllerState:
        """Zero integrals, T = m g, T' = 0 (docs/explanation/readings.md)."""
        return ControllerState(
            x_xi=np.zeros((count, 3)),
            x_psi=np.zeros(count),
            thrust=np.full(count, self.params.mass * self.params.gravity),
            thrust_rate=np.zeros(count),
        )

    @cached_property
    def _law(self) -> Mapped:
        return Mapped(self.law_function())

    @cached_property
    def _model(self) -> Mapped:
        x, memory = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("mem", MEMORY_SIZE)
        return Mapped(ca.Function("model", [x, memory], list(self.model_derivatives(x, memory))))

    def model_acceleration(self, state: QuadState, memory: ControllerState) -> np.ndarray:
        """xi'' (N, 3) of the nominal model with the controller's thrust: -g e3 + R e3 T / m."""
        return self._model(state.pack(), memory.pack())[0]

    def model_jerk(self, state: QuadState, memory: ControllerState) -> np.ndarray:
        """xi''' (N, 3) of the nominal model: (R S(w) e3 T + R e3 T') / m."""
        return self._model(state.pack(), memory.pack())[1]

    def compute(self, state: QuadState, reference: ReferenceJet, memory: ControllerState,
                acceleration: np.ndarray | None = None, jerk: np.ndarray | None = None) -> ControlOutput:
        """The control law at one instant for N vehicles (no state change).

        ``acceleration``, ``jerk`` (N, 3): the vehicle's measured/estimated xi'' and xi''' (Remark
        3.2); when omitted they come from the nominal model, which does not know b.
        """
        x, mem = state.pack(), memory.pack()
        if acceleration is None or jerk is None:
            model_acceleration, model_jerk = self._model(x, mem)
            acceleration = model_acceleration if acceleration is None else acceleration
            jerk = model_jerk if jerk is None else jerk
        (out,) = self._law(x, reference.rows(), mem, acceleration, jerk)
        return ControlOutput(memory.thrust, memory.thrust_rate, out[:, 0], out[:, 1:4], out[:, 8:11], out[:, 11],
                             out[:, 4:7], out[:, 7], out[:, 12:15], out[:, 15:18])


class BacksteppingStepper:
    """The controller of Sec. 3.3 advanced one period at a time from NumPy, for N vehicles of any
    simulator (rotorpy's, a real fleet's): the one period function the cascade's loop runs
    (:meth:`IntegralBackstepping.period_function`), mapped over the vehicles, with the
    controller's own states (the integrals X_xi, X_psi and the thrust T, T') kept inside.

    Each :meth:`step` takes:

    - ``states`` (N, 18): position (3), velocity (3), the rotation matrix R (body to world, 9,
      row-major) and the body rates (3), as :class:`~curvetrack.dynamics.quadrotor.QuadState`
      packs them;
    - ``references`` (N, 18): the reference jet, :meth:`ReferenceJet.rows` (position and its first
      four derivatives, yaw and its first two);
    - ``est`` (N, 6): what the vehicles' acceleration and jerk differ from the nominal model's —
      (b, b') / m for the "measured" reading of Remark 3.2, where b is the external force; zero
      (the default) for the "model" reading.

    It returns (N, 6) [T, T', T'', torque (3)]. The simulator applies the thrust
    T + T' s + T'' s² / 2 over the period (s from its start; Table 5.2's thrust limits) and holds
    the torques, before its own rotor limits. A non-finite output never leaves it: zero torque,
    the thrust held, counted in ``fallbacks``."""

    def __init__(self, controller: IntegralBackstepping, dt: float, count: int):
        self.controller, self.dt = controller, float(dt)
        self._period = Mapped(controller.period_function(self.dt))
        self.memory = controller.initial_state(count).pack()
        self.fallbacks = 0

    def step(self, states: np.ndarray, references: np.ndarray, est: np.ndarray | None = None) -> np.ndarray:
        states = np.atleast_2d(np.asarray(states, dtype=float))
        references = np.atleast_2d(np.asarray(references, dtype=float))
        count = self.memory.shape[0]
        if states.shape != (count, 18) or references.shape != (count, 18):
            raise ValueError(f"states, references: expected (N, 18) each with N = {count}, got {states.shape} and "
                             f"{references.shape}")
        est = np.zeros((count, 6)) if est is None else np.atleast_2d(np.asarray(est, dtype=float))
        u, self.memory, fallback = self._period(states, references, self.memory, est)
        self.fallbacks += int(np.count_nonzero(fallback))
        return u
