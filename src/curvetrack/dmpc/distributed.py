"""``mpc.mode = "distributed"``: Algorithm 4.1, ADMM among neighbours, for the agents of one
process — all robots of a simulation at once, or one robot in its own process — with whatever
carries their messages (:class:`~curvetrack.admm.network.Links`: every message arrives, a
simulated lossy network, or Zenoh). The agent steps are :mod:`curvetrack.admm.agent`'s.

Every local problem, for every neighbour count up to ``max_neighbours``, is built (or loaded from
the compiled cache) when the strategy is made, so no cycle builds anything; a robot with more
neighbours keeps the nearest (a pair is kept when each is among the other's ``max_neighbours``
nearest, so the sets stay symmetric, as ADMM needs), counted. A ``time_budget`` [s] ends ADMM
early: an iteration is not started when the cycle's elapsed time plus its longest iteration so
far would pass the budget (the reading of "stops after the iteration that crosses it" that keeps
a cycle within its period; the first iteration always runs); the apply rule acts on the last
completed iteration.
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Optional

import numpy as np

from curvetrack.admm.agent import AdmmSettings, applied_theta, fuse, propose, start_cycle, update_duals
from curvetrack.admm.network import Links, PerfectLinks
from curvetrack.dmpc.strategy import (
    CycleSolves,
    Footprint,
    Stopped,
    StrategyStep,
    ThetaStrategy,
    default_max_neighbours,
    register,
)
from curvetrack.mpc.problem import OcpSettings, build_local_problem

__all__ = ["DistributedMpc"]


@register("distributed")
class DistributedMpc(ThetaStrategy):
    """Algorithm 4.1 for ``count`` robots of the closed-loop model ``plant`` (the agents of
    ``links.rows``, or all of them)."""

    def __init__(self, plant, count: int, ocp: OcpSettings, admm: AdmmSettings, backend, comm_range: float,
                 links: Optional[Links] = None, max_neighbours: Optional[int] = None,
                 time_budget: Optional[float] = None, obstacles=None):
        self.plant, self.ocp, self.admm, self.backend = plant, ocp, admm, backend
        self.obstacles = obstacles if obstacles is not None and len(obstacles) else None
        self.comm_range, self.time_budget = float(comm_range), time_budget
        self.links = links if links is not None else PerfectLinks()
        self.rows = int(count) if self.links.rows is None else len(self.links.rows)
        self.max_neighbours = default_max_neighbours(count) if max_neighbours is None else int(max_neighbours)
        self.local_problems = {n: build_local_problem(plant, ocp, n) for n in range(self.max_neighbours + 1)}
        prepare = getattr(backend, "prepare", None)  # a backend's optional hook: build its solvers now
        if prepare is not None:
            for problem in self.local_problems.values():
                prepare(problem)

    @classmethod
    def from_blocks(cls, blocks, backend, links) -> "DistributedMpc":
        return cls(blocks.plant, blocks.count, blocks.ocp, blocks.admm, backend, blocks.comm_range, links,
                   blocks.max_neighbours, blocks.time_budget, blocks.obstacles)

    @classmethod
    def footprint(cls, count, steps, neighbours, solver, admm_iterations) -> Footprint:
        return Footprint(solves_per_cycle=count * admm_iterations, problem_bytes=2e5 * steps * (neighbours + 1),
                         build_seconds=(0.05 if solver == "ipopt" else 0.3) * min(neighbours + 1, 10))

    def initial_theta(self) -> np.ndarray:
        return np.tile(np.asarray(self.ocp.theta_d, dtype=float), (self.rows, 1))

    def step(self, cycle, measured, theta, should_stop=None) -> StrategyStep:
        """Algorithm 4.1, lines 5-17: the state broadcast and the neighbour sets, ``admm_iterations``
        rounds of proposals, fusion and dual updates, then the apply rule. A robot none of whose
        solves succeeded (or whose agent crashed) keeps its last theta."""
        started = time.perf_counter()
        view = self.links.begin(cycle, measured, theta, self.comm_range, self.max_neighbours)
        x0 = view.x0
        if self.links.stale_states == "predict" and view.age.any():
            x0 = self._predicted(x0, view.theta0, view.age)
        agents = start_cycle(view.nb.slots, x0, view.theta0, self.ocp.rho, self.admm.admm_reset, view.fixed)
        if self.obstacles is not None:  # each agent's own obstacles, from its own state: no message
            agents = replace(agents, obstacles=self.obstacles.horizon(x0[:, 0, :2], cycle * self.ocp.dt, self.ocp.dt,
                                                                      self.ocp.steps))
        agents, own_z, any_success, solves, stopped = self._iterate(view, agents, theta, started, should_stop)
        self.links.end()
        applied = applied_theta(agents, own_z, self.admm.apply, self.ocp.theta_max)
        bad = (~any_success | ~np.all(np.isfinite(applied), axis=1)) & view.computing
        keep = bad | ~view.computing  # a crashed agent applies nothing new
        applied[keep] = theta[keep]
        return StrategyStep(applied, view.nb.counts, int(bad.sum()), solves, int(view.truncated.sum()), stopped)

    def _iterate(self, view, agents, theta, started: float, should_stop):
        """The ADMM iterations of one cycle: (agents, own z, any solve succeeded per agent, the
        solves, whether the time budget stopped them)."""
        links, computing = self.links, view.computing
        robots = np.nonzero(computing)[0]
        names = robots if links.rows is None else np.asarray(links.rows)[robots]
        # asynchronous links return the latest values within the staleness bound: nothing older is
        # kept from earlier iterations, and a slot without a fresh value keeps its y and z ("drop")
        stale = links.on_loss == "stale" and not links.asynchronous
        missing_rule = "drop" if links.asynchronous else (links.on_loss or "stale")
        last = (np.zeros(view.theta0.shape), np.zeros(view.theta0.shape), np.zeros(view.nb.mask.shape, dtype=bool))
        any_success = np.zeros(len(computing), dtype=bool)
        own_z, solves, longest = theta, CycleSolves(), 0.0  # longest: the longest iteration so far [s]
        for iteration in range(self.admm.admm_iterations):
            began = time.perf_counter()
            if iteration and self.time_budget is not None and began - started + longest > self.time_budget:
                return agents, own_z, any_success, solves, True  # the next iteration would end past the budget
            agents, sent_theta, sent_y, report = propose(agents, self.local_problems.__getitem__, self.backend)
            any_success |= report.success
            solves = solves.then(names, iteration, report.solve_time_s[robots], report.success[robots],
                                 [report.status[r] for r in robots], report.batched)
            incoming_theta, incoming_y, arrived = links.proposals(view, sent_theta, sent_y, iteration)
            if stale and arrived is not None:  # the proposals received this cycle, reader's layout
                last = (np.where(arrived[..., None], incoming_theta, last[0]),
                        np.where(arrived[..., None], incoming_y, last[1]), last[2] | arrived)
                incoming_theta, incoming_y, arrived = last
            own_z = fuse(agents, incoming_theta, incoming_y, arrived)
            received_z, came = links.consensus(view, own_z, iteration)
            agents = update_duals(agents, received_z, came, missing_rule)
            if should_stop is not None and should_stop():
                raise Stopped
            longest = max(longest, time.perf_counter() - began)
        return agents, own_z, any_success, solves, False

    def _predicted(self, x0: np.ndarray, theta: np.ndarray, age: np.ndarray) -> np.ndarray:
        """Slot states received ``age`` cycles ago, advanced age dt by the closed-loop model under
        the theta that came with them (RK4, one step per cycle; a fixed batch size, so one mapped
        function serves every cycle). Where the field is not finite, the state stays as received."""
        n, m, d = x0.shape
        rows = n * (self.max_neighbours + 1)
        states, thetas, ages = np.zeros((rows, d)), np.zeros((rows, 2)), np.zeros(rows, dtype=int)
        states[: n * m], thetas[: n * m], ages[: n * m] = x0.reshape(-1, d), theta.reshape(-1, 2), age.reshape(-1)
        for step in range(1, int(ages.max()) + 1):
            moving = ages >= step
            advanced = self.plant.trajectory(states, thetas, self.ocp.dt, 1, "rk4")[0]
            ok = moving & np.all(np.isfinite(advanced), axis=1)
            states[ok] = advanced[ok]
        return states[: n * m].reshape(n, m, d)
