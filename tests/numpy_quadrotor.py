"""A second, independent implementation of the quadrotor plant, in NumPy, for the tests only.

It is written from (2.1), the "+" mixer and the rotor limits directly (not from the symbolic
functions of curvetrack.dynamics.quadrotor), and steps N vehicles by RK4 one plant step at a
time, as the first implementation of the plant did. The tests hold the symbolic plant and the
whole cascade loop to it.
"""

from __future__ import annotations

import numpy as np

from curvetrack.dynamics.quadrotor import QuadrotorParams, QuadState, mixer, skew


def rotor_limits(thrust, torque, params: QuadrotorParams):
    """Each rotor force clipped to [0, f_max]: (applied thrust (N,), torque (N, 3), forces (N, 4))."""
    wrench = np.column_stack([thrust, torque])
    forces = np.clip(np.linalg.solve(mixer(params), wrench.T).T, 0.0, params.max_rotor_force)
    applied = forces @ mixer(params).T
    return applied[:, 0], applied[:, 1:], forces


def derivatives(params: QuadrotorParams, state: QuadState, thrust, torque, force):
    inertia = np.asarray(params.inertia)
    acceleration = state.rotation[:, :, 2] * (thrust / params.mass)[:, None] + force / params.mass
    acceleration[:, 2] -= params.gravity
    omega_rate = (torque - np.cross(state.omega, state.omega * inertia)) / inertia
    return state.velocity, acceleration, state.rotation @ skew(state.omega), omega_rate


def step(params: QuadrotorParams, state: QuadState, thrust, torque, force_at, t: float, dt: float) -> QuadState:
    """One RK4 step with the inputs held; ``force_at(t)`` (3,) or (N, 3); R pulled back onto SO(3)."""

    def shifted(base, slope, h):
        return QuadState(base.position + h * slope[0], base.velocity + h * slope[1], base.rotation + h * slope[2],
                         base.omega + h * slope[3])

    k1 = derivatives(params, state, thrust, torque, force_at(t))
    k2 = derivatives(params, shifted(state, k1, dt / 2), thrust, torque, force_at(t + dt / 2))
    k3 = derivatives(params, shifted(state, k2, dt / 2), thrust, torque, force_at(t + dt / 2))
    k4 = derivatives(params, shifted(state, k3, dt), thrust, torque, force_at(t + dt))
    new = shifted(state, tuple((a + 2 * b + 2 * c + d) / 6 for a, b, c, d in zip(k1, k2, k3, k4)), dt)
    r = new.rotation
    new.rotation = 0.5 * r @ (3 * np.eye(3) - np.swapaxes(r, -1, -2) @ r)
    return new


def period(params: QuadrotorParams, state: QuadState, thrust, rate, acceleration, torque, force_at, t: float,
           dt: float, steps: int):
    """A controller period as the cascade applies it: the thrust polynomial clipped to Table 5.2,
    the rotor limits and one RK4 step at each plant step. Returns (state, positions (steps, N, 3),
    saturated (steps, N), applied thrust and torque at the first step)."""
    positions, saturated, first = [], [], None
    for j in range(steps):
        s = j * dt
        demanded = np.clip(thrust + rate * s + 0.5 * acceleration * s * s, *params.thrust_limits)
        applied, tau, forces = rotor_limits(demanded, torque, params)
        saturated.append(np.any((forces <= 0) | (forces >= params.max_rotor_force), axis=1))
        first = (applied, tau) if first is None else first
        state = step(params, state, applied, tau, force_at, t + s, dt)
        positions.append(state.position)
    return state, np.array(positions), np.array(saturated), first
