"""The parameterized (distributed) MPC as a controller any robot loop can call.

:class:`DmpcController` does one MPC cycle for measured states — centralized (5.8), one NLP for
all robots, or distributed (Algorithm 4.1), ADMM among neighbours — and keeps what persists
between cycles: the last applied theta, the built problems, the solve log. Between cycles the
law is evaluated at any rate (:meth:`DmpcController.velocity`, :meth:`DmpcController.command`).
The simulator (:func:`curvetrack.sim.dmpc.simulate_dmpc`) uses it: one implementation of the
cycle.

Every local problem, for every neighbour count up to ``max_neighbours``, is built (or loaded
from the compiled cache) when the controller is made, so no cycle builds anything; a robot with
more neighbours keeps the nearest ones (a pair is kept when each is among the other's
``max_neighbours`` nearest, so the sets stay symmetric, as ADMM needs), counted. A
``time_budget`` [s] ends ADMM early: an iteration is not started when the cycle's elapsed time
plus its longest iteration so far would pass the budget (the reading of "stops after the
iteration that crosses it" that keeps a cycle within its period; the first iteration always
runs); the apply rule acts on the last completed iteration (counted in ``budget_stops``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Literal, Optional

import numpy as np

from curvetrack.admm.agent import (
    AdmmSettings,
    applied_theta,
    fuse,
    limited_neighbourhood,
    neighbour_pairs,
    propose,
    start_cycle,
    update_duals,
)
from curvetrack.admm.network import PerfectLinks
from curvetrack.mpc.problem import OcpSettings, build_central_problem, build_local_problem, pair_mask
from curvetrack.mpc.solution import SolverBackend
from curvetrack.params import Int, Params, PositiveFloat
from curvetrack.safety import SafetyFilter, SafetySettings, default_bounds

__all__ = ["DmpcLoop", "ControllerLimits", "DmpcController", "scenario_blocks", "safety_filter", "SolveLog",
           "MAX_NEIGHBOURS", "default_max_neighbours", "limited_neighbourhood", "Stopped"]

Mode = Literal["distributed", "centralized", "none"]
MAX_NEIGHBOURS = 10  # the cap of the default: local problems built up front, one per count 0..cap


CentralRepulsion = Literal["neighbours", "all"]


class DmpcLoop(Params):
    """How theta is chosen each cycle: ``"distributed"`` (Algorithm 4.1, ADMM among neighbours),
    ``"centralized"`` (one NLP (5.8) for all robots) or ``"none"`` (no optimisation: every robot
    applies a fixed theta, the law alone — a baseline). ``central_repulsion``: the pairs whose
    repulsion the centralized problem sums, ``"neighbours"`` (j in Theta_i, within range R at
    the cycle's start, as (5.8) is written) or ``"all"`` (every pair: a reading tried in
    docs/fidelity.md)."""

    mode: Mode = "distributed"
    central_repulsion: CentralRepulsion = "neighbours"


class ControllerLimits(Params):
    """``max_neighbours``: the local problems built up front, one per neighbour count 0..it
    (default: :func:`default_max_neighbours`); a robot with more neighbours keeps the nearest.
    ``time_budget`` [s per cycle]: ADMM does not start an iteration predicted (by the cycle's
    longest so far) to end past it (default: none)."""

    max_neighbours: Optional[Int(ge=1, le=100)] = None
    time_budget: Optional[PositiveFloat] = None


def default_max_neighbours(count: int) -> int:
    """What the robot count allows (count - 1), at most :data:`MAX_NEIGHBOURS`."""
    return max(0, min(count - 1, MAX_NEIGHBOURS))


class Stopped(Exception):
    """Raised between ADMM iterations when a stop was requested: the cycle is dropped."""


@dataclass
class SolveLog:
    """Every solve of a run, appended per ADMM iteration (or per central solve)."""

    cycle: list = field(default_factory=list)
    robot: list = field(default_factory=list)
    iteration: list = field(default_factory=list)
    time: list = field(default_factory=list)
    success: list = field(default_factory=list)
    status: list = field(default_factory=list)
    batched: bool = False

    def add(self, cycle: int, robots, iteration: int, times, success, status, batched: bool) -> None:
        count = len(robots)
        self.cycle.extend([cycle] * count)
        self.robot.extend(robots)
        self.iteration.extend([iteration] * count)
        self.time.extend(np.asarray(times, dtype=float).tolist())
        self.success.extend(np.asarray(success, dtype=bool).tolist())
        self.status.extend(status)
        self.batched = self.batched or batched

    def before(self, cycles: int) -> "SolveLog":
        keep = [c < cycles for c in self.cycle]
        pick = lambda values: [v for v, ok in zip(values, keep) if ok]  # noqa: E731
        return SolveLog(pick(self.cycle), pick(self.robot), pick(self.iteration), pick(self.time),
                        pick(self.success), pick(self.status), self.batched)


def scenario_blocks(scenario) -> dict:
    """The controller's blocks from a validated ``kind = "dmpc"`` scenario (duck-typed: its
    ``curve``, ``robots`` and ``mpc`` tables): the closed-loop ``plant`` (its law on the curve),
    ``ocp``, ``loop``, ``admm``, ``comm_range``, ``max_neighbours``, ``time_budget``. The
    simulator's configuration is built from the same (experiments/dmpc.py)."""
    from curvetrack.curves.planar import curve_from_expression
    from curvetrack.fields.planar import ParameterizedFieldLaw
    from curvetrack.mpc.costs import AvoidanceSettings

    robots, mpc = scenario.robots, scenario.mpc
    law = ParameterizedFieldLaw(curve_from_expression(scenario.curve.text, name=scenario.curve.name),
                                convergence=mpc.convergence)
    avoidance = AvoidanceSettings.pick(mpc, scheme=mpc.avoidance, radius=robots.radius,
                                       eps_e=mpc.eps_e if mpc.eps_e is not None else 4 * robots.radius**2)
    plant = robots.build(law)
    return {"plant": plant, "ocp": OcpSettings.pick(mpc, avoidance=avoidance), "loop": DmpcLoop.pick(mpc),
            "admm": AdmmSettings.pick(mpc), "comm_range": robots.range, "max_neighbours": mpc.max_neighbours,
            "time_budget": mpc.time_budget, "safety": safety_filter(scenario, plant),
            "baseline_theta": getattr(getattr(scenario, "baseline", None), "theta", None)}


def safety_filter(scenario, plant) -> Optional[SafetyFilter]:
    """A scenario's safety filter (None with ``safety.filter = "none"``, or no ``[safety]``): on
    the plant's command (velocity or acceleration), bounded by ``max_speed`` or
    ``max_acceleration`` (default :func:`~curvetrack.safety.filter.default_bounds` of theta_max
    and kv), constraints from the neighbours within ``robots.range``."""
    safety, robots = getattr(scenario, "safety", None), scenario.robots
    if safety is None or not safety.active:
        return None
    speed, acceleration = default_bounds(scenario.mpc.theta_max, robots.kv)
    if plant.command_kind == "velocity":
        bound = safety.max_speed if safety.max_speed is not None else speed
    else:
        bound = safety.max_acceleration if safety.max_acceleration is not None else acceleration
    if safety.filter == "orca":
        from curvetrack.safety.orca import OrcaFilter

        return OrcaFilter(SafetySettings.pick(safety), radius=robots.radius, comm_range=robots.range, bound=bound,
                          command=plant.command_kind, dim=2)
    return SafetyFilter(SafetySettings.pick(safety), radius=robots.radius, comm_range=robots.range, bound=bound,
                        command=plant.command_kind, dim=2)


class DmpcController:
    """One MPC cycle at a time for ``count`` robots of a closed-loop model ``plant`` (its law
    holds the curve): :meth:`step` on measured states returns the theta (N, 2) to apply.

    ``backend`` solves the problems (default: ``"auto"``, the fast one where a C compiler is
    present); ``max_neighbours`` (default :func:`default_max_neighbours`) the local problems
    built up front; ``time_budget`` [s per cycle] ends ADMM before an iteration that would
    cross it. The controller keeps ``theta`` (the last applied), ``log`` (every solve), ``cycle``,
    ``cycle_times_s``, ``budget_stops``, ``fallbacks`` (robots x cycles that kept their last
    theta because no solve succeeded) and ``truncated`` (robot-cycles that lost a neighbour to
    ``max_neighbours``)."""

    def __init__(self, plant, count: int, ocp: OcpSettings = OcpSettings(), loop: DmpcLoop = DmpcLoop(),
                 admm: AdmmSettings = AdmmSettings(), comm_range: float = 1.5, backend: Optional[SolverBackend] = None,
                 max_neighbours: Optional[int] = None, time_budget: Optional[float] = None, network=None, links=None,
                 safety: Optional[SafetyFilter] = None, baseline_theta: Optional[tuple[float, float]] = None):
        from curvetrack.mpc.backends import make_backend, resolve_solver

        self.plant, self.law, self.count = plant, plant.law, int(count)
        self.ocp, self.loop, self.admm, self.comm_range = ocp, loop, admm, float(comm_range)
        self.backend = backend if backend is not None else make_backend(resolve_solver("auto")[0])
        self.max_neighbours = default_max_neighbours(count) if max_neighbours is None else int(max_neighbours)
        self.time_budget = time_budget
        self.safety = safety  # applied by velocity() and command(); the simulator applies it at every sub-step
        self.last_filter = None  # the last FilterResult of velocity() / command()
        self.network = network  # a SimulatedNetwork (admm.network), or None: every message arrives
        if network is not None and loop.mode != "distributed":
            raise ValueError("network: the communication model applies to the distributed mode")
        # mode "none": the theta every robot applies (default theta_d), the law alone
        self.baseline_theta = np.asarray(ocp.theta_d if baseline_theta is None else baseline_theta, dtype=float)
        if np.max(np.abs(self.baseline_theta)) > ocp.theta_max:
            raise ValueError(f"baseline.theta: {self.baseline_theta.tolist()} lies outside the bound theta_max = "
                             f"{ocp.theta_max:g}")
        self.links = links if links is not None else (network if network is not None else PerfectLinks())
        rows = self.count if self.links.rows is None else len(self.links.rows)
        self.theta = np.tile(np.asarray(ocp.theta_d, dtype=float), (rows, 1))  # before the first solve
        self.log = SolveLog()
        self.cycle = 0
        self.cycle_times_s: list[float] = []
        self.budget_stops = self.fallbacks = self.truncated = 0
        self.last_counts = np.zeros(rows, dtype=int)
        prepare = getattr(self.backend, "prepare", None)
        if loop.mode == "none":
            self.central = None
            self.local_problems = {}
            problems = []
        elif loop.mode == "centralized":
            self.central = build_central_problem(plant, ocp, self.count)
            if time_budget is not None and getattr(self.backend, "max_wall_time", False) is None:
                self.backend.max_wall_time = time_budget  # the one solve of a cycle gets the budget
            self.local_problems: dict[int, object] = {}
            problems = [self.central]
        else:
            self.central = None
            self.local_problems = {n: build_local_problem(plant, ocp, n) for n in range(self.max_neighbours + 1)}
            problems = list(self.local_problems.values())
        if prepare is not None:  # compile or create the solvers now, not in a cycle
            for problem in problems:
                prepare(problem)

    @classmethod
    def from_scenario(cls, scenario, backend: Optional[SolverBackend] = None) -> "DmpcController":
        """From a validated ``kind = "dmpc"`` scenario (its curve, ``[robots]`` and ``[mpc]``; its
        ``[network]`` and ``[[fault]]``, when given, as a :class:`~curvetrack.admm.network.SimulatedNetwork`:
        the agents' side of a fault — a crashed or stuck robot's body is the caller's to stop)."""
        from curvetrack.admm.network import network_for
        from curvetrack.mpc.backends import backend_for

        count, mpc = scenario.robots.count, scenario.mpc
        network = network_for(scenario.network, scenario.fault, count, mpc.dt, mpc.admm_iterations, scenario.seed)
        return cls(count=count, backend=backend if backend is not None else backend_for(mpc), network=network,
                   **scenario_blocks(scenario))

    # -- between cycles -------------------------------------------------------------------------
    def velocity(self, positions: np.ndarray, theta: Optional[np.ndarray] = None) -> np.ndarray:
        """The law's velocity kappa (N, 2) at ``positions`` (single integrators: the command),
        through the safety filter when the controller has one (on these measured positions of all
        N robots; each robot's answer depends only on its neighbours within range)."""
        positions = np.asarray(positions, dtype=float)
        kappa = self.law.velocity(positions, self.theta if theta is None else theta)
        if self.safety is None:
            return kappa
        self.last_filter = self.safety(positions, kappa)
        return self.last_filter.command

    def command(self, positions: np.ndarray, velocities: np.ndarray, theta: Optional[np.ndarray] = None,
                step: Optional[float] = None) -> np.ndarray:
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
        self.last_filter = self.safety(positions, acceleration, velocities, step=step)
        return self.last_filter.command

    # -- one cycle -------------------------------------------------------------------------------
    def step(self, positions: np.ndarray, velocities: Optional[np.ndarray] = None,
             should_stop: Optional[Callable[[], bool]] = None) -> np.ndarray:
        """One MPC cycle on measured ``positions`` (N, 2) (and ``velocities`` for double
        integrators, default zero): the theta (N, 2) to apply until the next cycle. A robot none
        of whose solves succeeded keeps its last theta. ``should_stop()`` is checked between
        ADMM iterations (:class:`Stopped` is raised and nothing of the cycle is kept)."""
        started = time.perf_counter()
        positions = np.asarray(positions, dtype=float)
        measured = positions if self.plant.state_dim == 2 else np.concatenate(
            [positions, np.zeros_like(positions) if velocities is None else np.asarray(velocities, float)], axis=1)
        log_size = len(self.log.cycle)
        try:
            if self.loop.mode == "none":
                theta, counts, fell_back = self._fixed(measured)
            elif self.central is not None:
                theta, counts, fell_back = self._centralized(measured)
            else:
                theta, counts, fell_back = self._distributed(measured, started, should_stop)
        except Stopped:
            self._truncate_log(log_size)
            raise
        self.fallbacks += fell_back
        self.theta, self.last_counts = theta, counts
        self.cycle += 1
        self.cycle_times_s.append(time.perf_counter() - started)
        return theta.copy()

    def _truncate_log(self, size: int) -> None:
        for name in ("cycle", "robot", "iteration", "time", "success", "status"):
            del getattr(self.log, name)[size:]

    def _pairs_and_counts(self, measured):
        """The neighbour pairs (rows < cols) within range of all robots, and each robot's count."""
        rows, cols = neighbour_pairs(measured[:, :2], self.comm_range)
        return rows, cols, np.bincount(np.concatenate([rows, cols]), minlength=self.count)

    def _fixed(self, measured):
        """Mode "none": no optimisation, every robot applies the baseline theta (its neighbours
        within range are still counted, for the trace)."""
        return np.tile(self.baseline_theta, (self.count, 1)), self._pairs_and_counts(measured)[2], 0

    def _centralized(self, measured):
        """One solve of (5.8) for everyone; on failure everyone keeps the last theta."""
        n = self.count
        rows, cols, counts = self._pairs_and_counts(measured)
        if self.loop.central_repulsion == "all":
            rows, cols = np.triu_indices(n, 1)
        params = np.concatenate([measured.ravel(), pair_mask(n, rows, cols)])[None]
        result = self.backend.solve(self.central, params, self.theta.reshape(1, -1))
        self.log.add(self.cycle, [-1], 0, result.solve_time_s, result.success, result.status, result.batched)
        if not result.success[0]:
            return self.theta.copy(), counts, n
        theta = np.clip(result.theta[0].reshape(n, 2), -self.ocp.theta_max, self.ocp.theta_max)
        return theta, counts, 0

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

    def _distributed(self, measured, started: float, should_stop):
        """Algorithm 4.1, lines 5-17, for the agents of :attr:`links` (all robots in process; one
        robot in its own process): the same steps whatever carries the messages."""
        links = self.links
        view = links.begin(self.cycle, measured, self.theta, self.comm_range, self.max_neighbours)
        self.truncated += int(view.truncated.sum())
        x0 = view.x0
        if links.stale_states == "predict" and view.age.any():
            x0 = self._predicted(x0, view.theta0, view.age)
        agents = start_cycle(view.nb.slots, x0, view.theta0, self.ocp.rho, self.admm.admm_reset, view.fixed)
        computing = view.computing
        robots = np.nonzero(computing)[0]
        names = robots if links.rows is None else np.asarray(links.rows)[robots]
        stale = links.on_loss == "stale"
        if stale:  # proposals received this cycle, reader's layout
            last_theta, last_y = np.zeros(view.theta0.shape), np.zeros(view.theta0.shape)
            has_last = np.zeros(view.nb.mask.shape, dtype=bool)
        any_success = np.zeros(len(computing), dtype=bool)
        own_z = self.theta
        longest = 0.0  # the longest ADMM iteration of this cycle so far, s
        for iteration in range(self.admm.admm_iterations):
            began = time.perf_counter()
            if iteration and self.time_budget is not None and began - started + longest > self.time_budget:
                self.budget_stops += 1  # the next iteration would end past the budget
                break
            agents, sent_theta, sent_y, report = propose(agents, self.local_problems.__getitem__, self.backend)
            any_success |= report.success
            self.log.add(self.cycle, names.tolist(), iteration, report.solve_time_s[robots], report.success[robots],
                         [report.status[r] for r in robots], report.batched)
            incoming_theta, incoming_y, arrived = links.proposals(view, sent_theta, sent_y, iteration)
            if stale and arrived is not None:
                last_theta = np.where(arrived[..., None], incoming_theta, last_theta)
                last_y = np.where(arrived[..., None], incoming_y, last_y)
                has_last |= arrived
                incoming_theta, incoming_y, arrived = last_theta, last_y, has_last
            own_z = fuse(agents, incoming_theta, incoming_y, arrived)
            received_z, came = links.consensus(view, own_z, iteration)
            agents = update_duals(agents, received_z, came, links.on_loss or "stale")
            if should_stop is not None and should_stop():
                raise Stopped
            longest = max(longest, time.perf_counter() - began)
        links.end()
        theta = applied_theta(agents, own_z, self.admm.apply, self.ocp.theta_max)
        bad = (~any_success | ~np.all(np.isfinite(theta), axis=1)) & computing
        theta[bad | ~computing] = self.theta[bad | ~computing]  # a crashed agent applies nothing new
        return theta, view.nb.counts, int(bad.sum())
