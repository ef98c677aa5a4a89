"""θ strategies: how each robot's two law parameters θ = (θ₁, θ₂) are chosen every MPC cycle.

One small interface, :class:`ThetaStrategy`: the measured states of the robots a process
chooses for and the θ they applied last go in; the θ to apply until the next cycle comes out,
as a :class:`StrategyStep` with what the cycle did (each robot's neighbour count, the robots
that fell back to their last θ, the cycle's solves). Three implementations, each in its own
module and registered here under its ``mpc.mode``:

- ``"none"``: :class:`~curvetrack.dmpc.fixed.FixedTheta`, the law at a fixed θ (a baseline);
- ``"centralized"``: :class:`~curvetrack.dmpc.centralized.CentralizedMpc`, one NLP (5.8);
- ``"distributed"``: :class:`~curvetrack.dmpc.distributed.DistributedMpc`, Algorithm 4.1.

:class:`~curvetrack.dmpc.controller.DmpcController` composes one with the law and the safety
filter. A fourth strategy drops in by subclassing :class:`ThetaStrategy` in a module of its own
and decorating it with :func:`register`: ``mpc.mode`` accepts every registered name.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, ClassVar, Literal, Optional

import numpy as np
from pydantic import field_validator
from pydantic_core import PydanticCustomError

from curvetrack.params import Int, Params, PositiveFloat
from curvetrack.safety.barrier import neighbour_pairs

if TYPE_CHECKING:  # pragma: no cover - types only
    from curvetrack.admm.network import Links
    from curvetrack.dmpc.blocks import DmpcBlocks
    from curvetrack.mpc.solution import SolverBackend

__all__ = ["ThetaStrategy", "StrategyStep", "CycleSolves", "SolveLog", "DmpcLoop", "ControllerLimits", "Stopped",
           "STRATEGIES", "register", "strategy_for", "default_max_neighbours", "MAX_NEIGHBOURS", "neighbour_counts",
           "Footprint"]

MAX_NEIGHBOURS = 10  # the cap of the default: local problems built up front, one per count 0..cap
CentralRepulsion = Literal["neighbours", "all"]
StopCheck = Optional[Callable[[], bool]]


class Stopped(Exception):
    """Raised between ADMM iterations when a stop was requested: the cycle is dropped."""


@dataclass(frozen=True)
class CycleSolves:
    """The solves of one cycle, one entry per solve: the robot (-1: the centralized problem),
    the ADMM iteration, the wall time [s], success and status; ``batched`` when the times are
    a batch's time divided by its size."""

    robots: tuple = ()
    iterations: tuple = ()
    times: tuple = ()
    success: tuple = ()
    status: tuple = ()
    batched: bool = False

    def then(self, robots, iteration: int, times, success, status, batched: bool) -> "CycleSolves":
        """These solves and one more batch of them (one ADMM iteration, or a central solve)."""
        robots = np.asarray(robots, dtype=int).tolist()
        return CycleSolves(self.robots + tuple(robots), self.iterations + (int(iteration),) * len(robots),
                           self.times + tuple(np.asarray(times, dtype=float).tolist()),
                           self.success + tuple(np.asarray(success, dtype=bool).tolist()),
                           self.status + tuple(status), self.batched or bool(batched))


@dataclass(frozen=True)
class StrategyStep:
    """What one cycle of a strategy chose: ``theta`` (B, 2) to apply; ``counts`` (B,) each
    robot's neighbours (within range, for the record); ``fell_back`` robots that kept their last
    theta (no solve succeeded); the cycle's ``solves``; ``truncated`` robots that lost a
    neighbour to ``max_neighbours``; ``budget_stopped`` when the time budget ended it early."""

    theta: np.ndarray
    counts: np.ndarray
    fell_back: int = 0
    solves: CycleSolves = CycleSolves()
    truncated: int = 0
    budget_stopped: bool = False


@dataclass
class SolveLog:
    """Every solve of a run, cycle after cycle (the controller appends each cycle's
    :class:`CycleSolves`; a cycle stopped part-way adds nothing)."""

    cycle: list = field(default_factory=list)
    robot: list = field(default_factory=list)
    iteration: list = field(default_factory=list)
    time: list = field(default_factory=list)
    success: list = field(default_factory=list)
    status: list = field(default_factory=list)
    batched: bool = False

    def add(self, cycle: int, solves: CycleSolves) -> None:
        self.cycle.extend([cycle] * len(solves.robots))
        self.robot.extend(solves.robots)
        self.iteration.extend(solves.iterations)
        self.time.extend(solves.times)
        self.success.extend(solves.success)
        self.status.extend(solves.status)
        self.batched = self.batched or solves.batched

    def window(self, first: int, stop: int) -> "SolveLog":
        """The solves of cycles ``first`` .. ``stop`` - 1, their cycles counted from ``first``."""
        keep = [first <= c < stop for c in self.cycle]
        pick = lambda values: [v for v, ok in zip(values, keep) if ok]  # noqa: E731
        return SolveLog([c - first for c in pick(self.cycle)], pick(self.robot), pick(self.iteration),
                        pick(self.time), pick(self.success), pick(self.status), self.batched)

    def record(self) -> dict:
        """The solve fields of a :class:`~curvetrack.sim.dmpc.DmpcTrace`, as arrays."""
        return {"solve_cycle": np.asarray(self.cycle, dtype=int), "solve_robot": np.asarray(self.robot, dtype=int),
                "solve_iteration": np.asarray(self.iteration, dtype=int),
                "solve_time_s": np.asarray(self.time, dtype=float),
                "solve_success": np.asarray(self.success, dtype=bool), "solve_status": list(self.status),
                "solve_batched": self.batched}


@dataclass(frozen=True)
class Footprint:
    """What a strategy costs, for the estimate that refuses a run too large before it is built:
    solves per cycle, the bytes of its built problems, the seconds to build them, and how the
    time of one solve scales (1: a local problem; N: the centralized problem)."""

    solves_per_cycle: float
    problem_bytes: float
    build_seconds: float
    solve_scale: float = 1.0
    memory_keys: str = "mpc.horizon"


STRATEGIES: dict[str, type["ThetaStrategy"]] = {}


def register(mode: str):
    """Class decorator: make the strategy the one ``mpc.mode = mode`` names."""

    def decorate(strategy: type["ThetaStrategy"]) -> type["ThetaStrategy"]:
        strategy.mode = mode
        STRATEGIES[mode] = strategy
        return strategy

    return decorate


def strategy_for(mode: str) -> type["ThetaStrategy"]:
    """The registered strategy of ``mode`` (ValueError for an unknown one)."""
    try:
        return STRATEGIES[mode]
    except KeyError:
        raise ValueError(f"mpc.mode: unknown strategy {mode!r} (known: {', '.join(STRATEGIES)})") from None


class ThetaStrategy:
    """How theta is chosen each cycle (see the module docstring). ``rows`` robots: all N in a
    simulation, one in a robot's own process."""

    mode: ClassVar[str] = ""
    rows: int

    @classmethod
    def from_blocks(cls, blocks: "DmpcBlocks", backend: "SolverBackend", links: "Links") -> "ThetaStrategy":
        """This strategy for a run's blocks (``backend`` solves its problems, ``links`` carry its
        messages; a strategy takes what it needs of them)."""
        raise NotImplementedError

    @classmethod
    def footprint(cls, count: int, steps: int, neighbours: int, solver: str, admm_iterations: int) -> Footprint:
        """What it costs (:class:`Footprint`) for ``count`` robots, ``steps`` horizon steps, up to
        ``neighbours`` neighbours each, with the backend ``solver``."""
        raise NotImplementedError

    def initial_theta(self) -> np.ndarray:
        """The theta (rows, 2) applied before the first cycle."""
        raise NotImplementedError

    def step(self, cycle: int, measured: np.ndarray, theta: np.ndarray, should_stop: StopCheck = None) -> StrategyStep:
        """One cycle on the ``measured`` states (rows, d), ``theta`` (rows, 2) the last applied;
        ``should_stop()`` may be checked between iterations (raise :class:`Stopped`)."""
        raise NotImplementedError


def neighbour_counts(positions: np.ndarray, comm_range: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The neighbour pairs (rows < cols) of robots within ``comm_range`` and each robot's count."""
    rows, cols = neighbour_pairs(positions[:, :2], comm_range)
    return rows, cols, np.bincount(np.concatenate([rows, cols]), minlength=len(positions))


class DmpcLoop(Params):
    """How theta is chosen each cycle: ``mode`` names a registered strategy — ``"distributed"``
    (Algorithm 4.1, ADMM among neighbours), ``"centralized"`` (one NLP (5.8) for all robots) or
    ``"none"`` (no optimisation: every robot applies a fixed theta, the law alone — a baseline).
    ``central_repulsion``: the pairs whose repulsion the centralized problem sums,
    ``"neighbours"`` (j in Theta_i, within range R at the cycle's start, as (5.8) is written) or
    ``"all"`` (every pair: a reading tried in docs/explanation/fidelity.md)."""

    mode: str = "distributed"
    central_repulsion: CentralRepulsion = "neighbours"

    @field_validator("mode", mode="before")
    @classmethod
    def _registered(cls, value):
        if not isinstance(value, str) or value not in STRATEGIES:
            known = [repr(name) for name in STRATEGIES]
            expected = " or ".join([", ".join(known[:-1]), known[-1]]) if len(known) > 1 else "".join(known)
            raise PydanticCustomError("literal_error", "Input should be {expected}", {"expected": expected})
        return value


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
