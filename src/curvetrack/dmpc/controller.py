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

import time
from typing import Callable, Optional

import numpy as np

from curvetrack.admm.network import Links, PerfectLinks, network_for
from curvetrack.dmpc.blocks import DmpcBlocks, compose
from curvetrack.dmpc.strategy import SolveLog, ThetaStrategy, strategy_for
from curvetrack.mpc.backends import backend_for
from curvetrack.mpc.solution import SolverBackend

__all__ = ["DmpcController"]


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

    @classmethod
    def from_blocks(cls, blocks: DmpcBlocks, backend: Optional[SolverBackend] = None,
                    links: Optional[Links] = None) -> "DmpcController":
        """The controller of a run's blocks: its strategy (``blocks.loop.mode``) built now, with
        every problem; ``backend`` (default: the blocks' solver); ``links`` (default: the simulated
        network of the blocks' ``[network]`` and faults, or perfect links when nothing is lost)."""
        network = network_for(blocks.network, blocks.faults, blocks.count, blocks.ocp.dt, blocks.admm.admm_iterations,
                              blocks.network_seed) if links is None else None
        backend = backend if backend is not None else backend_for(blocks.solver)
        carrier = links if links is not None else network if network is not None else PerfectLinks()
        strategy = strategy_for(blocks.loop.mode).from_blocks(blocks, backend, carrier)
        return cls(strategy, blocks.plant, safety=blocks.safety, network=network, dt=blocks.ocp.dt)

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

    def velocity(self, positions: np.ndarray, theta: Optional[np.ndarray] = None, t: Optional[float] = None) -> np.ndarray:
        """The law's velocity kappa (N, 2) at ``positions`` (single integrators: the command),
        through the safety filter when the controller has one (on these measured positions of all
        N robots; each robot's answer depends only on its neighbours within range; ``t`` [s]: where
        moving obstacles are, default the start of the cycle under way)."""
        positions = np.asarray(positions, dtype=float)
        kappa = self.law.velocity(positions, self.theta if theta is None else theta)
        if self.safety is None:
            return kappa
        self.last_filter = self.safety(positions, kappa, t=self._time(t))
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
        return self.last_filter.command

    # -- one cycle -------------------------------------------------------------------------------
    def step(self, positions: np.ndarray, velocities: Optional[np.ndarray] = None,
             should_stop: Optional[Callable[[], bool]] = None) -> np.ndarray:
        """One MPC cycle on measured ``positions`` (N, 2) (and ``velocities`` for double
        integrators, default zero): the theta (N, 2) to apply until the next cycle. A robot none
        of whose solves succeeded keeps its last theta. ``should_stop()`` is checked between
        ADMM iterations (:class:`~curvetrack.dmpc.strategy.Stopped` is raised and nothing of the
        cycle is kept)."""
        started = time.perf_counter()
        positions = np.asarray(positions, dtype=float)
        measured = positions if self.plant.state_dim == 2 else np.concatenate(
            [positions, np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)], axis=1)
        chosen = self.strategy.step(self.cycle, measured, self.theta, should_stop)
        self.log.add(self.cycle, chosen.solves)
        self.fallbacks += chosen.fell_back
        self.truncated += chosen.truncated
        self.budget_stops += int(chosen.budget_stopped)
        self.theta, self.last_counts = chosen.theta, chosen.counts
        self.cycle += 1
        self.cycle_times_s.append(time.perf_counter() - started)
        return chosen.theta.copy()
