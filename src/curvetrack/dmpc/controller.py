"""The parameterized DMPC as a controller any robot loop can call: a θ strategy, the law and the
safety filter, composed.

:class:`DmpcController` does one MPC cycle for measured states with its
:class:`~curvetrack.dmpc.strategy.ThetaStrategy` (the law at a fixed θ, the centralized MPC
(5.8) or the distributed one, Algorithm 4.1, as ``mpc.mode`` says) and keeps what persists
between cycles: the last applied θ, the solve log, the counters. Between cycles the law is
evaluated at any rate (:meth:`DmpcController.velocity`, :meth:`DmpcController.command`), through
the safety filter when there is one. The simulator (:func:`curvetrack.sim.dmpc.simulate_dmpc`)
and a swarm's agents use it: one implementation of the cycle.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np
from pydantic import ValidationError

from curvetrack.admm.network import Links, PerfectLinks, network_for
from curvetrack.dmpc.blocks import DmpcBlocks, compose
from curvetrack.dmpc.strategy import SolveLog, ThetaStrategy, strategy_for
from curvetrack.mpc.backends import backend_for
from curvetrack.mpc.solution import SolverBackend
from curvetrack.safety.filter import FilterCounts
from curvetrack.starts import load_kd_tree

__all__ = ["DmpcController", "ControllerDiagnostics"]


@dataclass(frozen=True)
class ControllerDiagnostics:
    """What a controller did so far: MPC ``cycles``, local ``solves`` and ``solver_failures``,
    ``fallbacks`` (robots x cycles that kept their last theta), ``budget_stops``,
    ``neighbours_truncated``; the safety filter's ``filter_steps`` (robot-calls filtered),
    ``filter_interventions`` (changed) and ``filter_infeasible`` (braked at the bound)."""

    cycles: int
    solves: int
    solver_failures: int
    fallbacks: int
    budget_stops: int
    neighbours_truncated: int
    filter_steps: int
    filter_interventions: int
    filter_infeasible: int


def _revalidated(name: str, table, changes: dict):
    """The scenario table ``name`` with ``changes``, through its own rules; ValueError in one line
    naming the key."""
    try:
        return type(table).model_validate({**table.model_dump(), **changes})
    except ValidationError as error:
        first = error.errors()[0]
        where = ".".join(str(part) for part in first["loc"] if not isinstance(part, int))
        message = first["msg"].removeprefix("Value error, ")
        raise ValueError(f"{name}.{where}: {message}" if where else f"{name}.{message}") from None


class DmpcController:
    """One MPC cycle at a time: :meth:`step` on measured states returns the theta (N, 2) to
    apply. ``strategy`` chooses theta; ``plant`` is the closed-loop model (its law holds the
    curve); ``safety`` (a :class:`~curvetrack.safety.SafetyFilter`, or None) filters what
    :meth:`velocity` and :meth:`command` return; ``network``, a simulated network the strategy's
    messages pass through (None: none, or another carrier). The controller keeps ``theta`` (the
    last applied), ``log`` (every solve), ``cycle``, ``cycle_times_s``, ``budget_stops``,
    ``fallbacks`` (robots x cycles that kept their last theta because no solve succeeded),
    ``truncated`` (robot-cycles that lost a neighbour to ``max_neighbours``) and
    ``last_counts`` (each robot's neighbours in the last cycle)."""

    def __init__(self, strategy: ThetaStrategy, plant, safety=None, network=None, dt: float = 0.1):
        self.strategy, self.plant, self.law = strategy, plant, plant.law
        self.dt = float(dt)  # the cycle [s]: where moving obstacles are between cycles
        self.safety = safety  # applied by velocity() and command(); the simulator applies it at every sub-step
        self.network = network
        self.last_filter = None  # the last FilterResult of velocity() / command()
        self.theta = strategy.initial_theta()
        self.count = strategy.rows
        self.log = SolveLog()
        self.cycle = 0
        self.cycle_times_s: list[float] = []
        self.budget_stops = self.fallbacks = self.truncated = 0
        self.last_counts = np.zeros(strategy.rows, dtype=int)
        self.filter_counts = FilterCounts()  # every filter call of velocity(), command(), unicycle()
        self.host_dt: Optional[float] = None  # for_host(): the host's step [s] and MPC cycles per host steps
        self.steps_per_cycle = 1
        self.chosen: dict = {}
        self._host_calls = 0
        load_kd_tree()  # every cycle pairs the robots with it (neighbour counts, links, filter)

    @classmethod
    def from_blocks(cls, blocks: DmpcBlocks, backend: Optional[SolverBackend] = None,
                    links: Optional[Links] = None) -> "DmpcController":
        """The controller of a run's blocks: its strategy (``blocks.loop.mode``) built now, with
        every problem; ``backend`` (default: the blocks' solver); ``links`` (default: the simulated
        network of the blocks' ``[network]`` and faults, or perfect links when nothing is lost)."""
        network = network_for(blocks.network, blocks.faults, blocks.count, blocks.ocp.dt, blocks.admm.admm_iterations,
                              blocks.network_seed, blocks.admm.synchrony, blocks.admm.staleness) if links is None else None
        backend = backend if backend is not None else backend_for(blocks.solver)
        carrier = links if links is not None else network if network is not None else PerfectLinks()
        strategy = strategy_for(blocks.loop.mode).from_blocks(blocks, backend, carrier)
        return cls(strategy, blocks.plant, safety=blocks.safety, network=network, dt=blocks.ocp.dt)

    @classmethod
    def for_host(cls, scenario, host_dt: float, positions, cycle: Optional[float] = None,
                 backend: Optional[SolverBackend] = None) -> "DmpcController":
        """The controller of a host's loop (another simulator, a robot fleet) that steps every
        ``host_dt`` [s] and places the robots itself: ``positions`` (N, 2), or unicycles' poses
        (N, 3), are the starts (the scenario's count, start box and duration are not used). The
        MPC's cycle is the whole number of host steps nearest the scenario's ``mpc.dt`` (or
        ``cycle``, which must be one), its horizon the whole number of cycles nearest
        ``mpc.horizon``; what was chosen is in ``chosen``. Call :meth:`host_step` every host step.
        ValueError (one line) for a step that does not divide the cycle, or bad positions."""
        if not (isinstance(host_dt, (int, float)) and math.isfinite(host_dt) and host_dt > 0):
            raise ValueError(f"host_dt: must be a positive number of seconds (got {host_dt!r})")
        mpc = scenario.mpc
        if cycle is None:
            steps = max(1, round(mpc.dt / host_dt))
        else:
            steps = round(cycle / host_dt)
            if steps < 1 or abs(steps * host_dt - cycle) > 1e-9 * max(1.0, cycle):
                raise ValueError(f"host_dt: {host_dt:g} s does not divide the MPC cycle {cycle:g} s")
        dt = steps * host_dt
        horizon = max(1, round(mpc.horizon / dt)) * dt
        poses = np.asarray(positions, dtype=float)
        width = 3 if scenario.robots.dynamics == "unicycle" else 2
        if poses.ndim != 2 or poses.shape[1] != width or len(poses) == 0 or not np.all(np.isfinite(poses)):
            what = "poses (N, 3) [x, y, heading]" if width == 3 else "positions (N, 2)"
            raise ValueError(f"positions: expected finite {what}, got an array of shape {poses.shape}")
        robots = {"count": len(poses), "positions": [tuple(p) for p in poses[:, :2].tolist()], "start_box": None}
        if width == 3:
            robots["headings"] = poses[:, 2].tolist()
        # the tables re-validated with the host's choices (their rules: whole steps, starts apart, ...)
        tables = {name: _revalidated(name, getattr(scenario, name), changes)
                  for name, changes in (("mpc", {"dt": dt, "horizon": horizon}), ("robots", robots))}
        controller = cls.from_scenario(scenario.model_copy(update={**tables, "duration": dt}), backend)
        controller.host_dt, controller.steps_per_cycle = float(host_dt), int(steps)
        controller.chosen = {"mpc.dt": dt, "mpc.horizon": horizon, "host steps per cycle": int(steps)}
        return controller

    def host_step(self, positions, velocities=None, t: Optional[float] = None) -> np.ndarray:
        """One step of the host's loop (:meth:`for_host`): an MPC cycle every ``steps_per_cycle``
        calls (the first call included), then the command to apply until the next host step —
        velocities (N, 2) (single integrators), accelerations (N, 2) (double integrators,
        ``velocities`` given), or unicycles' (v, omega) (N, 2) at ``positions`` = poses (N, 3) —
        through the safety filter when there is one."""
        if self._host_calls % self.steps_per_cycle == 0:
            self.step(positions, velocities)
        now = t if t is not None else self._host_calls * (self.host_dt or 0.0)
        self._host_calls += 1
        if self.plant.state_dim == 3:
            return self.unicycle(positions, t=now)
        if self.plant.state_dim == 4:
            return self.command(positions, velocities, step=self.host_dt, t=now)
        return self.velocity(self.measured_states(positions), t=now, step=self.host_dt)

    @property
    def diagnostics(self) -> ControllerDiagnostics:
        """What the controller did so far (:class:`ControllerDiagnostics`)."""
        return ControllerDiagnostics(
            cycles=self.cycle, solves=len(self.log.success), solver_failures=sum(1 for ok in self.log.success if not ok),
            fallbacks=self.fallbacks, budget_stops=self.budget_stops, neighbours_truncated=self.truncated,
            filter_steps=self.filter_counts.steps, filter_interventions=self.filter_counts.interventions,
            filter_infeasible=self.filter_counts.infeasible)

    @classmethod
    def from_scenario(cls, scenario, backend: Optional[SolverBackend] = None,
                      links: Optional[Links] = None) -> "DmpcController":
        """From a validated ``kind = "dmpc"`` scenario (its blocks: :func:`~curvetrack.dmpc.blocks.compose`;
        its ``[network]`` and ``[[fault]]``, when given, as a simulated network: the agents' side
        of a fault — a crashed or stuck robot's body is the caller's to stop)."""
        return cls.from_blocks(compose(scenario), backend, links)

    # -- between cycles -------------------------------------------------------------------------
    def _time(self, t: Optional[float]) -> float:
        """``t``, or the start of the cycle under way (the last :meth:`step`'s)."""
        return float(t) if t is not None else max(self.cycle - 1, 0) * self.dt

    def velocity(self, positions: np.ndarray, theta: Optional[np.ndarray] = None, t: Optional[float] = None,
                 step: Optional[float] = None) -> np.ndarray:
        """The law's velocity kappa (N, 2) at ``positions`` (single integrators: the command),
        through the safety filter when the controller has one (on these measured positions of all
        N robots; each robot's answer depends only on its neighbours within range; ``t`` [s]: where
        moving obstacles are, default the start of the cycle under way; ``step`` [s]: how long
        the velocity is held, which caps the barrier's rate at 1 / step so that the margin holds
        between calls too)."""
        positions = np.asarray(positions, dtype=float)
        kappa = self.law.velocity(positions, self.theta if theta is None else theta)
        if self.safety is None:
            return kappa
        self.last_filter = self.safety(positions, kappa, step=step, t=self._time(t))
        self.filter_counts.add(self.last_filter)
        return self.last_filter.command

    def command(self, positions: np.ndarray, velocities: np.ndarray, theta: Optional[np.ndarray] = None,
                step: Optional[float] = None, t: Optional[float] = None) -> np.ndarray:
        """Double integrators (5.12): the acceleration (N, 2) J(kappa) v - k_v (v - kappa), through
        the safety filter when the controller has one (``step`` [s]: how long it is held, for the
        filter's braking fallback)."""
        if self.plant.state_dim != 4:
            raise ValueError("command() is for double integrators; single integrators take velocity()")
        positions, velocities = np.asarray(positions, float), np.asarray(velocities, float)
        states = np.concatenate([positions, velocities], axis=1)
        acceleration = self.plant.command(states, self.theta if theta is None else np.asarray(theta, float))
        if self.safety is None:
            return acceleration
        self.last_filter = self.safety(positions, acceleration, velocities, step=step, t=self._time(t))
        self.filter_counts.add(self.last_filter)
        return self.last_filter.command

    def measured_states(self, positions, velocities=None) -> np.ndarray:
        """The states (N, d) of measured ``positions`` — (N, 2), or unicycles' poses (N, 3) [x, y,
        psi] — and ``velocities`` (N, 2) of double integrators (default zero); ValueError naming
        the expected shape for anything else (a (2, N) array, the wrong robot count, a non-finite
        entry)."""
        d, count = self.plant.state_dim, self.count
        width = 3 if d == 3 else 2
        what = "poses (N, 3) [x, y, heading]" if d == 3 else "positions (N, 2)"
        positions = np.asarray(positions, dtype=float)
        if positions.ndim != 2 or positions.shape != (count, width):
            raise ValueError(f"positions: expected {what} with N = {count} robots, got an array of shape "
                             f"{positions.shape}")
        if not np.all(np.isfinite(positions)):
            raise ValueError(f"positions: row {int(np.argmax(~np.all(np.isfinite(positions), axis=1)))} is not finite")
        if d != 4:
            if velocities is not None:
                raise ValueError(f"velocities: only double integrators take them (these robots are {self.plant.name})")
            return positions
        velocities = np.zeros_like(positions) if velocities is None else np.asarray(velocities, dtype=float)
        if velocities.shape != (count, 2) or not np.all(np.isfinite(velocities)):
            raise ValueError(f"velocities: expected finite velocities (N, 2) with N = {count}, got shape "
                             f"{velocities.shape}")
        return np.concatenate([positions, velocities], axis=1)

    def unicycle(self, poses: np.ndarray, theta: Optional[np.ndarray] = None, t: Optional[float] = None) -> np.ndarray:
        """Unicycles: the commands (v, omega) (N, 2) [m/s, rad/s] at ``poses`` (N, 3): the law's
        velocity at the points ahead, through the safety filter when there is one, realised within
        the limits (:class:`~curvetrack.dynamics.planar.Unicycle`)."""
        if self.plant.state_dim != 3:
            raise ValueError("unicycle() is for robots.dynamics = \"unicycle\"")
        poses = self.measured_states(poses)
        command = self.plant.command(poses, self.theta if theta is None else theta)
        if self.safety is not None:
            self.last_filter = self.safety(self.plant.point(poses), command, t=self._time(t))
            self.filter_counts.add(self.last_filter)
            command = self.last_filter.command
        return self.plant.controls(poses, command)

    # -- one cycle -------------------------------------------------------------------------------
    def step(self, positions: np.ndarray, velocities: Optional[np.ndarray] = None,
             should_stop: Optional[Callable[[], bool]] = None) -> np.ndarray:
        """One MPC cycle on measured ``positions`` (N, 2), or poses (N, 3) of unicycles (and
        ``velocities`` for double integrators, default zero; :meth:`measured_states`): the theta
        (N, 2) to apply until the next cycle. A robot none
        of whose solves succeeded keeps its last theta. ``should_stop()`` is checked between
        ADMM iterations (:class:`~curvetrack.dmpc.strategy.Stopped` is raised and nothing of the
        cycle is kept)."""
        started = time.perf_counter()
        measured = self.measured_states(positions, velocities)
        chosen = self.strategy.step(self.cycle, measured, self.theta, should_stop)
        self.log.add(self.cycle, chosen.solves)
        self.fallbacks += chosen.fell_back
        self.truncated += chosen.truncated
        self.budget_stops += int(chosen.budget_stopped)
        self.theta, self.last_counts = chosen.theta, chosen.counts
        self.cycle += 1
        self.cycle_times_s.append(time.perf_counter() - started)
        return chosen.theta.copy()
