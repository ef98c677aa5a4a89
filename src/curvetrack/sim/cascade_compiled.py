"""The cascade's 100 Hz / 1 kHz loops compiled: controller, plant and collision checks in C.

:func:`controller_function` is the backstepping law of
:meth:`~curvetrack.controllers.backstepping.IntegralBackstepping.compute` for one vehicle in
CasADi SX (the same formulas; the tests hold the two to round-off), with the gains, the nominal
model, the robust term and the anti-windup baked in. It is generated with the plant's period
(:mod:`curvetrack.dynamics.quadrotor_fast`) and ``cascade_chunk.c`` into one library; one call
runs up to a guidance period of controller periods for all vehicles and returns what the trace
samples. The guidance (10 Hz) and everything that is not per-period stays in Python.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from curvetrack.codegen import compile_library, default_threads
from curvetrack.controllers.backstepping import IntegralBackstepping
from curvetrack.dynamics.quadrotor import QuadrotorParams, QuadState
from curvetrack.dynamics.quadrotor_fast import _period_function

__all__ = ["controller_function", "CompiledCascade", "ChunkResult"]

_CHUNK = Path(__file__).with_name("cascade_chunk.c")
E3 = ca.DM([0.0, 0.0, 1.0])


def controller_function(controller: IntegralBackstepping) -> ca.Function:
    """ctrl(x (18), ref (18), mem (6), est (6)) -> [T'', torque (3), z1 (3), z4, E1 (3), E_psi, z2 (3), z3 (3)].

    x = [xi, xi', R row-major, w]; ref = [xi_r .. 4th derivative, psi_r, psi_r', psi_r'']; mem =
    [X_xi, X_psi, T, T']; est = what is added to the model's xi'', xi''' ((b, b') / m when
    "measured", zeros for "model")."""
    g, params = controller.gains, controller.params
    m, grav = params.mass, params.gravity
    k1, k2, kx, k3, k4 = (ca.DM(list(v)) for v in (g.k1, g.k2, g.k_xi, g.k3, g.k4))
    x, ref, mem, est = ca.SX.sym("x", 18), ca.SX.sym("ref", 18), ca.SX.sym("mem", 6), ca.SX.sym("est", 6)
    position, velocity, omega = x[0:3], x[3:6], x[15:18]
    rotation = ca.reshape(x[6:15], 3, 3).T
    r_pos, r_vel, r_acc, r_jerk, r_snap = (ref[3 * i : 3 * i + 3] for i in range(5))
    yaw, yaw_rate, yaw_acc = ref[15], ref[16], ref[17]
    x_xi, x_psi, thrust, thrust_rate = mem[0:3], mem[3], mem[4], mem[5]
    axis = rotation[:, 2]
    s_e3 = ca.cross(omega, E3)
    r_s_e3 = ca.mtimes(rotation, s_e3)
    r_ss_e3 = ca.mtimes(rotation, ca.cross(omega, s_e3))
    acceleration = axis * (thrust / m) - grav * E3 + est[0:3]
    jerk = (r_s_e3 * thrust + axis * thrust_rate) / m + est[3:6]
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
    body = ca.mtimes(rotation.T, rhs)
    safe_thrust = ca.fmax(thrust, 1e-6)
    p_dot, q_dot, thrust_acceleration = -body[1] / safe_thrust, body[0] / safe_thrust, body[2]
    phi = ca.atan2(rotation[2, 1], rotation[2, 2])
    theta = -ca.asin(ca.fmin(ca.fmax(rotation[2, 0], -1.0), 1.0))
    psi = ca.atan2(rotation[1, 0], rotation[0, 0])
    sf, cf, st, ct = ca.sin(phi), ca.cos(phi), ca.sin(theta), ca.cos(theta)
    p, q, r = omega[0], omega[1], omega[2]
    phi_rate = p + (sf * q + cf * r) * st / ct
    theta_rate = cf * q - sf * r
    psi_rate = (sf * q + cf * r) / ct
    folded = np.pi - (psi - yaw)  # wrap_angle: pi - mod(pi - a, 2 pi), mod as numpy's (floor)
    yaw_error = np.pi - (folded - 2 * np.pi * ca.floor(folded / (2 * np.pi)))
    yaw_error_rate = psi_rate - yaw_rate
    z4 = yaw_error_rate + g.k5 * yaw_error
    phi6 = yaw_acc - g.k5 * yaw_error_rate - g.k6 * z4 - yaw_error - g.k_psi * x_psi
    drift = (cf * q - sf * r) * phi_rate / ct + (sf * q + cf * r) * st * theta_rate / ct**2
    r_dot = (ct * (phi6 - drift) - sf * q_dot) / cf
    inertia = ca.DM(list(params.inertia))
    omega_dot = ca.vertcat(p_dot, q_dot, r_dot)
    torque = omega_dot * inertia + ca.cross(omega, omega * inertia)
    limits = ca.DM(list(params.torque_limits))
    yaw_saturated = ca.fabs(torque[2]) > limits[2]
    torque = ca.fmin(ca.fmax(torque, -limits), limits)
    if controller.anti_windup:
        z4 = ca.if_else(yaw_saturated, 0.0, z4)
    out = ca.vertcat(thrust_acceleration, torque, z1, z4, e0, yaw_error, z2, z3)
    return ca.Function("ctrl", [x, ref, mem, est], [ca.cse(out)])


@dataclass(frozen=True)
class ChunkResult:
    periods: int  # controller periods done (< K when the state became non-finite)
    diverged: bool
    start_states: np.ndarray  # (k, N, 18) at each period's start
    applied: np.ndarray  # (k, N, 4) thrust, torque at each period's first plant step
    closest: np.ndarray  # (k,) smallest pair distance over each period's plant steps


class CompiledCascade:
    """Controller + plant + collision checks for N vehicles over up to K periods per call."""

    MAX_STEPS = 64  # plant steps per controller period (cascade_chunk.c)

    def __init__(self, controller: IntegralBackstepping, plant_params: QuadrotorParams, dt_plant: float, steps: int,
                 dt_control: float, contact: float, threads: int | None = None):
        if steps > self.MAX_STEPS:
            raise ValueError(f"at most {self.MAX_STEPS} plant steps per controller period")
        functions = [controller_function(controller), _period_function(plant_params, dt_plant, steps)]
        self._library = ctypes.CDLL(str(compile_library("cascade", functions, (_CHUNK,))))
        threads = default_threads() if threads is None else threads
        self._library.cascade_chunk.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 12
        self.steps = steps
        self._opts = np.array([dt_control, *controller.params.thrust_limits, contact, threads])

    def run(self, x: np.ndarray, memory: np.ndarray, references: np.ndarray, estimates: np.ndarray,
            forces: np.ndarray, colliding: np.ndarray, saturated: np.ndarray, counters: np.ndarray) -> ChunkResult:
        """x (N, 18) and memory (N, 6) are advanced in place; references (K, N, 18), estimates (K, 6),
        forces (K, 2 steps + 1, 3); colliding (N, N) uint8, saturated (N,) int64, counters (2,) int64."""
        count, periods = x.shape[0], references.shape[0]
        references = np.ascontiguousarray(references, dtype=float)
        estimates = np.ascontiguousarray(estimates, dtype=float)
        forces = np.ascontiguousarray(forces, dtype=float)
        start = np.empty((periods, count, 18))
        applied = np.empty((periods, count, 4))
        closest = np.empty(periods)
        done = self._library.cascade_chunk(
            count, periods, self.steps, *(a.ctypes.data for a in (self._opts, x, memory, references, estimates, forces,
                                                                  start, applied, closest, colliding, saturated,
                                                                  counters)))
        if done < 0:
            raise MemoryError("cascade_chunk: out of memory")
        return ChunkResult(done, bool(counters[1]), start[:done], applied[:done], closest[:done])


def pack_state(state: QuadState) -> np.ndarray:
    n = state.count
    return np.ascontiguousarray(np.concatenate([state.position, state.velocity, state.rotation.reshape(n, 9),
                                                state.omega], axis=1))


def unpack_state(x: np.ndarray) -> QuadState:
    n = x.shape[0]
    return QuadState(x[:, 0:3].copy(), x[:, 3:6].copy(), x[:, 6:15].reshape(n, 3, 3).copy(), x[:, 15:18].copy())
