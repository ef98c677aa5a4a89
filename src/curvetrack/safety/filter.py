"""The safety filter: each robot's command changed as little as possible so that every barrier
constraint of its neighbours within range (:mod:`curvetrack.safety.barrier`) and its bounds
hold — a QP of ``dim`` variables per robot, all robots in one call, no Python loop over robots.

Two solvers of the same QPs (the constraints are the one CasADi definition, ``barrier_row``):

- ``"exact"`` (the default): ``filter_driver.c`` compiled with the generated ``barrier_row``;
  neighbours from a hash grid, the exact solution by active sets (at most ``dim`` active
  constraints). Needs a C compiler.
- ``"proxsuite"``: the reference. Neighbours from a k-d tree, the constraints from the mapped
  ``barrier_row``, each robot's QP solved by ProxQP (proxsuite, batched and solved in
  parallel; setting the batch up is a Python loop over the robots that have a neighbour).

With the "stopping" barrier and the step known, both then take the sampled-data step: each
robot's command scaled towards its braking by the least ``barrier_step`` of its neighbours (and
:func:`~curvetrack.safety.barrier.obstacle_step` of its obstacles), so that every pair's condition
holds exactly over the held sub-step.

Infeasible (or a non-finite input): the documented fallback, braking at the bound — a velocity
command becomes 0; an acceleration command braking along its velocity, ``-v min(bound, |v| /
step) / |v|`` with the stopping barrier, else ``clip(-v / step, -bound, bound)``, the hardest
braking that does not reverse within the step — counted as ``infeasible``.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from curvetrack.codegen import CompileError, Mapped, compile_library, default_threads, threads_for
from curvetrack.safety.barrier import (SafetySettings, barrier_row, barrier_step, neighbour_pairs, obstacle_rows,
                                      obstacle_step, stopping_brake)

__all__ = ["SafetyFilter", "FilterResult", "default_bounds", "FilterCounts", "make_filter", "command_bound"]

_DRIVER = Path(__file__).with_name("filter_driver.c")
Command = Literal["velocity", "acceleration"]


@dataclass(frozen=True)
class FilterResult:
    """The filtered commands (N, dim); per robot, ``status`` 0 unchanged, 1 changed, 2
    infeasible (braking fallback), 3 a non-finite input (braking fallback); ``counts`` the
    neighbour constraints it had."""

    command: np.ndarray
    status: np.ndarray
    counts: np.ndarray

    @property
    def interventions(self) -> int:
        return int(np.count_nonzero(self.status > 0))

    @property
    def infeasible(self) -> int:
        return int(np.count_nonzero(self.status >= 2))


@dataclass
class FilterCounts:
    """Robot-steps the filter changed (``interventions``, infeasible ones included) and those
    it found infeasible (``infeasible``), over a run; ``steps`` robot-steps filtered."""

    interventions: int = 0
    infeasible: int = 0
    steps: int = 0

    def add(self, result: FilterResult) -> None:
        self.interventions += result.interventions
        self.infeasible += result.infeasible
        self.steps += len(result.status)


def make_filter(settings: SafetySettings, radius: float, comm_range: float, bound: float, command: Command = "velocity",
                dim: int = 2, obstacles=None, turn_rate: Optional[float] = None):
    """The filter ``settings.filter`` names (None for "none"): :class:`SafetyFilter` (barrier
    certificates) or, for "orca", :class:`~curvetrack.safety.orca.OrcaFilter`, for robots of
    ``radius`` within ``comm_range`` of each other, commands of kind ``command`` bounded by
    ``bound`` per component (unicycles: their points ahead, whose velocity turns at most at
    ``turn_rate``)."""
    if not settings.active:
        return None
    settings = SafetySettings.pick(settings)
    comm_range = settings.reach(comm_range)  # what its range sensors see
    if settings.filter == "orca":
        from curvetrack.safety.orca import OrcaFilter

        return OrcaFilter(settings, radius=radius, comm_range=comm_range, bound=bound, command=command, dim=dim,
                          obstacles=obstacles)
    return SafetyFilter(settings, radius=radius, comm_range=comm_range, bound=bound, command=command, dim=dim,
                        obstacles=obstacles, turn_rate=turn_rate)


def command_bound(settings: SafetySettings, command: Command, theta_max: float, kv: float) -> float:
    """The box on each component of a planar robot's command: ``max_speed`` (velocity commands)
    or ``max_acceleration`` (acceleration commands), by default :func:`default_bounds`."""
    speed, acceleration = default_bounds(theta_max, kv)
    if command == "velocity":
        return settings.max_speed if settings.max_speed is not None else speed
    return settings.max_acceleration if settings.max_acceleration is not None else acceleration


def default_bounds(theta_max: float, kv: float) -> tuple[float, float]:
    """The command bounds a scenario's dynamics give (per component): max_speed = sqrt(2)
    theta_max (the law's speed |kappa| <= |theta| with G = tanh), max_acceleration = 2 kv
    max_speed (the double integrator's kv (kappa - v) from rest is at most kv max_speed; twice
    that leaves room for the field's J v term)."""
    speed = math.sqrt(2.0) * theta_max
    return speed, 2.0 * kv * speed


@dataclass
class SafetyFilter:
    """The filter of ``settings`` for robots of radius ``radius`` [m] in ``dim`` dimensions whose
    command is a ``"velocity"`` (single integrators, quadrotors' field velocity) or an
    ``"acceleration"`` (double integrators), bounded per component by ``bound``; constraints
    from the neighbours within ``comm_range``."""

    settings: SafetySettings
    radius: float
    comm_range: float
    bound: float
    command: Command = "velocity"
    dim: int = 2
    threads: int = field(default_factory=default_threads)
    obstacles: object = None  # curvetrack.obstacles.Obstacles: their barriers too (module barrier.py)
    turn_rate: Optional[float] = None  # rad/s: unicycles' points ahead turn their velocity at most this fast

    def __post_init__(self):
        if self.obstacles is not None and not len(self.obstacles):
            self.obstacles = None
        if self.dim not in (2, 3):
            raise ValueError("the safety filter works in 2 or 3 dimensions")
        self.distance = 2.0 * self.radius + self.settings.margin
        if not self.distance < self.comm_range:
            raise ValueError(f"safety.margin: 2 r + margin = {self.distance:g} m must be less than the range "
                             f"{self.comm_range:g} m (a neighbour would be seen only once too close)")
        self.function = barrier_row(self.dim, self.command, self.settings.barrier)
        self.step_function = barrier_step(self.dim, self.command, self.settings.barrier)
        self.sampled = self.command == "acceleration" and self.settings.barrier == "stopping"
        self.prm = np.array([self.distance, self.settings.gamma, self.bound, 0.0], dtype=float)
        self._library = None
        self._mapped = None
        self._mapped_step = None
        self.solver = self.settings.solver
        if self.solver == "exact":
            try:
                self._library = ctypes.CDLL(str(compile_library("safety", [self.function, self.step_function],
                                                                (_DRIVER,))))
            except CompileError:
                self.solver = "proxsuite"  # no compiler: the reference solves the same QPs
            else:
                self._library.ct_safety_filter.argtypes = (
                    [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 4 + [ctypes.c_double, ctypes.c_double]
                    + [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 3 + [ctypes.c_int] + [ctypes.c_void_p] * 3
                    + [ctypes.c_int])

    # -- the filter --------------------------------------------------------------------------------
    def __call__(self, positions: np.ndarray, commands: np.ndarray, velocities: Optional[np.ndarray] = None,
                 step: Optional[float] = None, t: float = 0.0) -> FilterResult:
        """Filter ``commands`` (N, dim) of robots at ``positions`` (N, dim) (measured) with
        ``velocities`` (N, dim; double integrators). ``step`` [s]: how long the command is held
        (the braking fallback of an acceleration); ``t`` [s]: where the moving obstacles are."""
        positions = np.ascontiguousarray(positions, dtype=float)
        commands = np.ascontiguousarray(commands, dtype=float)
        velocities = np.zeros_like(positions) if velocities is None else np.ascontiguousarray(velocities, dtype=float)
        prm = self.parameters(step)
        gamma, tau = float(prm[1]), float(prm[3])
        geometry = None if self.obstacles is None else self._obstacle_geometry(positions, velocities, t)
        extra = self.obstacle_constraints(positions, velocities, t, gamma, tau, room=(prm[0] - self.distance) / 2,
                                          geometry=geometry)
        if self.solver == "exact":
            out, status, counts = self._exact(positions, commands, velocities, extra, prm)
        else:
            out, status, counts = self._reference(positions, commands, velocities, extra, prm)
        fallback = status >= 2
        if fallback.any():
            out[fallback] = self.brake(velocities[fallback], step)
        if tau > 0 and self.obstacles is not None:
            self._obstacle_step(velocities, out, status, t, gamma, tau, geometry)
        return FilterResult(out, status, counts)

    def parameters(self, step: Optional[float] = None) -> np.ndarray:
        """The constraint functions' prm = [D, gamma, a_max, tau] for a command held ``step``
        seconds: the rate capped (:meth:`rate`), tau the step for the sampled "stopping" barrier
        (else 0)."""
        gamma = self.rate(step)
        tau = float(step) if self.sampled and step is not None and step > 0 else 0.0
        distance = self.distance + self.turning_room(step)
        if gamma == self.settings.gamma and tau == 0.0 and distance == self.distance:
            return self.prm
        return np.array([distance, gamma, self.bound, tau], dtype=float)

    def turning_room(self, step: Optional[float] = None) -> float:
        """What unicycles' points ahead may stray from straight segments over a sub-step: with
        (v, omega) held the velocity of the point ahead turns at omega, so it strays at most
        |omega| |u| t^2 / 2 from q + u t; a pair, 2 turn_rate sqrt(dim) bound step^2 / 2, kept as
        extra distance (docs/explanation/safety.md, "Sample and hold"). 0 for the others."""
        if self.turn_rate is None or step is None or step <= 0 or self.command != "velocity":
            return 0.0
        return float(self.turn_rate) * math.sqrt(self.dim) * self.bound * float(step) ** 2

    def rate(self, step: Optional[float] = None) -> float:
        """The barrier's rate for a command held ``step`` seconds: ``gamma``, but for velocities
        at most 1 / step. Then the margin holds between the samples too: with a held velocity
        |dp + t dv|^2 >= |dp|^2 + 2 t dp.dv >= D^2 + (1 - gamma t) h >= D^2 for t <= step
        (docs/explanation/safety.md, "Sample and hold"). The same cap for the sampled "stopping"
        barrier: h(tau) >= (1 - gamma tau) h needs gamma tau <= 1."""
        gamma = float(self.settings.gamma)
        if (self.command == "velocity" or self.sampled) and step is not None and step > 0:
            return min(gamma, 1.0 / float(step))
        return gamma

    def brake(self, velocities: np.ndarray, step: Optional[float] = None) -> np.ndarray:
        """The fallback command (module docstring)."""
        if self.command == "velocity":
            return np.zeros_like(velocities)
        velocities = np.where(np.isfinite(velocities), velocities, 0.0)
        if self.sampled:  # the braking the stopping barrier counts on
            return stopping_brake(velocities, self.bound, step)
        if step is None or step <= 0:
            norm = np.max(np.abs(velocities), axis=1, keepdims=True)
            return -self.bound * np.divide(velocities, norm, out=np.zeros_like(velocities), where=norm > 0)
        return np.clip(-velocities / step, -self.bound, self.bound)

    def obstacle_constraints(self, positions: np.ndarray, velocities: np.ndarray, t: float,
                             gamma: Optional[float] = None, tau: float = 0.0, room: float = 0.0, geometry=None):
        """Each robot's obstacle rows a (N, E, dim), b (N, E) and how many are valid (N,): those of
        the obstacles whose surface is within its range (and ``obstacles.sensing_range``), first
        (None without obstacles); ``room`` [m] added to r + margin (a unicycle's part of
        :meth:`turning_room`); ``geometry``: :meth:`_obstacle_geometry`'s, if already computed."""
        if self.obstacles is None:
            return None
        if geometry is None:
            geometry = self._obstacle_geometry(positions, velocities, t)
        signed, normal, relative, near = geometry
        a, b = obstacle_rows(signed, normal, relative, self.obstacles.acceleration(t), self.command,
                             self.settings.barrier, self.radius + self.settings.margin + room,
                             self.settings.gamma if gamma is None else gamma, self.bound, tau)
        order = np.argsort(~near, axis=1, kind="stable")
        a = np.ascontiguousarray(np.take_along_axis(a, order[..., None], axis=1))
        b = np.ascontiguousarray(np.take_along_axis(b, order, axis=1))
        return a, b, near.sum(axis=1).astype(np.int32)

    def _obstacle_geometry(self, positions, velocities, t):
        """Each robot's signed distance (N, O) to each obstacle, the normals (N, O, dim), its
        velocity relative to the obstacle's (velocity commands: the obstacle's velocity) and
        which obstacles it senses (within range and ``obstacles.sensing_range``)."""
        n, dim = positions.shape
        finite = np.all(np.isfinite(positions), axis=1)
        safe = np.where(finite[:, None], positions, 0.0)
        signed, normal = self.obstacles.distances(safe[:, : self.obstacles.dim], t)
        if self.obstacles.dim < dim:  # planar obstacles under 3-D robots are not a case; keep shapes right
            normal = np.concatenate([normal, np.zeros((n, len(self.obstacles), dim - self.obstacles.dim))], axis=2)
        vo = self.obstacles.velocity(t)[None]
        relative = vo.repeat(n, axis=0) if self.command == "velocity" else velocities[:, None, :] - vo
        reach = self.comm_range if self.obstacles.sensing_range is None else min(self.comm_range,
                                                                                  self.obstacles.sensing_range)
        return signed, normal, relative, (signed <= reach) & finite[:, None]

    def _obstacle_step(self, velocities, out, status, t, gamma, tau, geometry):
        """The "stopping" barrier's sampled-data step for the obstacles, in place: each robot's
        command scaled towards its braking so that every obstacle it senses keeps its condition
        over the sub-step (:func:`~curvetrack.safety.barrier.obstacle_step`), on the obstacles'
        ``geometry`` the rows were built from."""
        signed, normal, relative, near = geometry
        velocities = np.where(np.isfinite(velocities), velocities, 0.0)
        limit = obstacle_step(signed, normal, relative, self.obstacles.acceleration(t), velocities, out,
                              self.radius + self.settings.margin, gamma, self.bound, tau)
        lowest = np.min(np.where(near & np.isfinite(limit), limit, 1.0), axis=1, initial=1.0)
        lowest = np.where(np.all(np.isfinite(limit) | ~near, axis=1), lowest, 0.0)
        scaled = (lowest < 1.0) & (status < 2)
        if scaled.any():
            brake = stopping_brake(velocities[scaled], self.bound, tau)
            out[scaled] = brake + lowest[scaled, None] * (out[scaled] - brake)
            status[scaled] = np.maximum(status[scaled], 1)

    def _exact(self, positions, commands, velocities, extra=None, prm=None):
        n = positions.shape[0]
        out = np.empty_like(commands)
        status, counts = np.zeros(n, dtype=np.int32), np.zeros(n, dtype=np.int32)
        uses_velocity = self.command == "acceleration"
        rows = 0 if extra is None else extra[1].shape[1]
        ea, eb, ec = (None, None, None) if extra is None else (extra[0].ctypes.data, extra[1].ctypes.data,
                                                               extra[2].ctypes.data)
        done = self._library.ct_safety_filter(
            n, self.dim, positions.ctypes.data, velocities.ctypes.data if uses_velocity else None, commands.ctypes.data,
            (self.prm if prm is None else prm).ctypes.data, float(self.comm_range), float(self.bound),
            int(self.settings.neighbours),
            threads_for(self.threads), out.ctypes.data, status.ctypes.data, counts.ctypes.data, rows, ea, eb, ec,
            int(self.sampled))
        if done < 0:
            raise MemoryError("ct_safety_filter: out of memory")
        return out, status, counts

    # -- the reference ---------------------------------------------------------------------------
    def constraints(self, positions: np.ndarray, velocities: np.ndarray, prm: Optional[np.ndarray] = None,
                    step: Optional[float] = None):
        """Each robot's neighbour constraints as the reference builds them: directed edges
        (src, dst) (the nearest ``neighbours`` of each src within range, nearest first, ties by
        index) and their rows a (E, dim), b (E,), for a command held ``step`` seconds (or with
        ``prm``)."""
        if prm is None and step is not None:
            prm = self.parameters(step)
        n = positions.shape[0]
        finite = np.all(np.isfinite(positions), axis=1)
        index = np.nonzero(finite)[0]
        rows, cols = neighbour_pairs(positions[index], self.comm_range)
        rows, cols = index[rows], index[cols]
        src, dst = np.concatenate([rows, cols]), np.concatenate([cols, rows])
        distance = np.sum((positions[src] - positions[dst]) ** 2, axis=1)
        order = np.lexsort((dst, distance, src))
        src, dst = src[order], dst[order]
        starts = np.searchsorted(src, np.arange(n))
        rank = np.arange(len(src)) - starts[src] if len(src) else np.zeros(0, dtype=int)
        keep = rank < self.settings.neighbours
        src, dst = src[keep], dst[keep]
        if self._mapped is None:
            self._mapped = Mapped(self.function)
        if len(src):
            moving = self.command == "acceleration"
            vi = velocities[src] if moving else np.zeros((len(src), self.dim))
            dv = vi - velocities[dst] if moving else np.zeros((len(src), self.dim))
            a, b = self._mapped(positions[src] - positions[dst], dv, vi, self.prm if prm is None else prm)
        else:
            a, b = np.zeros((0, self.dim)), np.zeros((0, 1))
        return src, dst, a.reshape(-1, self.dim), b.reshape(-1)

    def _reference(self, positions, commands, velocities, extra=None, prm=None):
        from proxsuite import proxqp

        n, dim = positions.shape
        out = commands.copy()
        status, counts = np.zeros(n, dtype=int), np.zeros(n, dtype=int)
        finite = np.all(np.isfinite(positions), axis=1) & np.all(np.isfinite(commands), axis=1)
        if self.command == "acceleration":
            finite &= np.all(np.isfinite(velocities), axis=1)
        src, dst, a, b = self.constraints(positions, velocities, prm)
        counts[:] = np.bincount(src, minlength=n)
        edges = (src, dst)
        if extra is not None:  # the obstacles' rows, after each robot's neighbour rows (as the exact solver)
            valid = np.arange(extra[1].shape[1])[None, :] < extra[2][:, None]
            robots = np.nonzero(valid)[0]
            src = np.concatenate([src, robots])
            a = np.concatenate([a, extra[0][valid]])
            b = np.concatenate([b, extra[1][valid]])
            order = np.argsort(src, kind="stable")
            src, a, b = src[order], a[order], b[order]
        bad_row = ~(np.all(np.isfinite(a), axis=1) & np.isfinite(b))
        status[~finite] = 3
        status[np.unique(src[bad_row])] = 3
        starts = np.concatenate([[0], np.cumsum(np.bincount(src, minlength=n))])  # rows of each robot
        box = np.concatenate([np.eye(dim), -np.eye(dim)])
        # a robot whose command already meets its constraints keeps it exactly (as the exact solver)
        violated = np.zeros(n, dtype=bool)
        if len(src):
            excess = np.einsum("ij,ij->i", a, commands[src]) - b - 1e-9 * (1 + np.abs(b))
            np.logical_or.at(violated, src, excess > 0)
        outside = np.any(np.abs(commands) > self.bound * (1 + 1e-9) + 1e-9, axis=1)
        todo = np.nonzero((status == 0) & (violated | outside))[0]
        if len(todo) == 0:
            return self._neighbour_step(positions, velocities, out, status, edges, prm), status, counts
        batch = proxqp.dense.BatchQP()
        for i in todo:  # the reference: one ProxQP per robot to change
            rows = slice(starts[i], starts[i + 1])
            matrix = np.concatenate([a[rows], box])
            upper = np.concatenate([b[rows], np.full(2 * dim, self.bound)])
            qp = batch.init_qp_in_place(dim, 0, len(upper))
            settings = qp.settings
            settings.eps_abs, settings.eps_rel = 1e-10, 0.0
            settings.check_duality_gap, settings.eps_duality_gap_abs, settings.eps_duality_gap_rel = True, 1e-10, 0.0
            qp.init(np.eye(dim), -commands[i], None, None, matrix, np.full(len(upper), -1e20), upper)
        proxqp.dense.solve_in_parallel(batch, num_threads=max(1, threads_for(self.threads)))
        for k, i in enumerate(todo):
            result = batch.get(k).results
            if result.info.status == proxqp.PROXQP_SOLVED and np.all(np.isfinite(result.x)):
                out[i] = result.x
                status[i] = 1
            else:
                status[i] = 2
        return self._neighbour_step(positions, velocities, out, status, edges, prm), status, counts

    def _neighbour_step(self, positions, velocities, out, status, edges, prm):
        """The reference's sampled-data step (the "stopping" barrier, as the compiled driver):
        each robot's command scaled towards its braking by the least lambda of its neighbours'
        ``barrier_step``."""
        src, dst = edges
        if not self.sampled or prm is None or prm[3] <= 0 or len(src) == 0:
            return out
        if self._mapped_step is None:
            self._mapped_step = Mapped(self.step_function)
        keep = status[src] < 2
        src, dst = src[keep], dst[keep]
        if len(src) == 0:
            return out
        lam, brake = self._mapped_step(positions[src] - positions[dst], velocities[src] - velocities[dst],
                                       velocities[src], out[src], prm)
        lam = np.where(np.isfinite(lam.reshape(-1)), lam.reshape(-1), 0.0)
        lowest = np.ones(len(out))
        np.minimum.at(lowest, src, lam)
        brake = brake.reshape(-1, self.dim)
        first = np.zeros((len(out), self.dim))
        first[src] = brake  # the same for each of a robot's edges
        scaled = lowest < 1.0
        out[scaled] = first[scaled] + lowest[scaled, None] * (out[scaled] - first[scaled])
        status[scaled] = np.maximum(status[scaled], 1)
        return out
