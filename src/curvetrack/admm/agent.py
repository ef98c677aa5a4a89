"""The ADMM agent of Algorithm 4.1 as pure steps from received messages to sent messages.

Each robot i optimises its own theta and its neighbours' (slot 0 is i, slots 1..n the
neighbours Theta_i), and is the fusion centre of its own theta. One ADMM iteration is

1. :func:`propose` (line 10-11): solve the local problem (4.9) with the y, z it holds; send
   ``theta_ij, y_ij`` to each j in Theta_i + {i};
2. :func:`fuse` (line 12): from the proposals about itself ``theta_ji, y_ji`` compute
   ``z_i = mean_j (theta_ji + y_ji / rho)`` and send it to its neighbours;
3. :func:`update_duals` (line 14): on receiving ``z_j``, ``y_ij += rho (theta_ij - z_j)``.

All arrays carry a leading agents axis ``B`` and a slots axis ``M`` (padded, with a mask), so the
same functions run all agents of a simulation at once (B = N, messages routed by
:class:`Neighbourhood` as array gathers) or one robot in its own process (B = 1, messages from
the network). Nothing here mutates its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Literal

import numpy as np

from curvetrack.mpc.problem import ParametricProblem
from curvetrack.mpc.solution import SolverBackend, solve_groups
from curvetrack.params import Int, Params
from curvetrack.safety.barrier import neighbour_pairs

__all__ = [
    "AdmmSettings",
    "Neighbourhood",
    "AgentBatch",
    "SolveReport",
    "neighbourhood",
    "neighbourhood_from_pairs",
    "neighbour_pairs",
    "limited_neighbourhood",
    "start_cycle",
    "local_groups",
    "propose",
    "fuse",
    "update_duals",
    "applied_theta",
    "consensus_mean",
]

ApplyRule = Literal["theta_ii", "z"]
ResetRule = Literal["zero", "previous"]


class AdmmSettings(Params):
    """Algorithm 4.1's iteration count n_max per MPC cycle, what robot i applies after them
    (``apply``: theta_ii or its consensus value z_i), how y, z start each cycle
    (``admm_reset``: "zero" as lines 6-7, or "previous": z = the theta applied last), and
    whether the rounds wait (``synchrony = "sync"``) or not (``"async"``: each iteration takes
    the latest values received that are at most ``staleness`` of their sender's iterations old)."""

    admm_iterations: Int(gt=0, le=1000) = 5
    apply: ApplyRule = "theta_ii"
    admm_reset: ResetRule = "zero"
    # "sync": every round waits for its messages (Algorithm 4.1); "async": an agent never waits,
    # each iteration uses the latest values received, none older than `staleness` of the sender's
    # iterations (docs/explanation/asynchronous.md)
    synchrony: Literal["sync", "async"] = "sync"
    staleness: Int(ge=1, le=1000) = 2


@dataclass(frozen=True)
class Neighbourhood:
    """Who talks to whom in one MPC cycle (symmetric neighbour sets, (4.3)).

    ``slots[i, 0] = i``, ``slots[i, s]`` for s = 1..counts[i] are i's neighbours in increasing
    index order, -1 pads. ``reverse[i, s]`` is the slot that i occupies in the list of
    ``slots[i, s]``, so that a message i writes in slot s is read by ``slots[i, s]`` in slot
    ``reverse[i, s]``.
    """

    slots: np.ndarray  # (N, M) int
    reverse: np.ndarray  # (N, M) int
    counts: np.ndarray  # (N,) int, number of neighbours

    @property
    def mask(self) -> np.ndarray:
        return self.slots >= 0

    def route(self, outgoing: np.ndarray) -> np.ndarray:
        """Deliver per-slot messages: out[i, s] written by i about slots[i, s] arrives at
        ``slots[i, s]`` in slot ``reverse[i, s]``. outgoing (N, M, ...) -> incoming (N, M, ...)."""
        return self.deliver(outgoing)[0]

    def deliver(self, outgoing: np.ndarray, delivered: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`route` for the messages that arrived (``delivered`` (N, M) in the writer's layout,
        default all) and are used (``reverse`` >= 0): (incoming, arrived (N, M) in the reader's)."""
        usable = self.mask & (self.reverse >= 0)
        if delivered is not None:
            usable = usable & delivered
        incoming = np.zeros_like(outgoing)
        arrived = np.zeros(self.mask.shape, dtype=bool)
        rows, cols = np.nonzero(usable)
        to, slot = self.slots[rows, cols], self.reverse[rows, cols]
        incoming[to, slot] = outgoing[rows, cols]
        arrived[to, slot] = True
        return incoming, arrived

    def gather(self, per_agent: np.ndarray) -> np.ndarray:
        """Broadcast one value per agent to the slots that name it: (N, ...) -> (N, M, ...)."""
        out = per_agent[np.where(self.mask, self.slots, 0)]
        out[~self.mask] = 0
        return out


def neighbourhood(positions: np.ndarray, comm_range: float) -> Neighbourhood:
    """Neighbour sets Theta_i = {j != i : D_ij <= R} at ``positions`` (N, 2)."""
    rows, cols = neighbour_pairs(positions, comm_range)
    return neighbourhood_from_pairs(positions.shape[0], rows, cols)


def neighbourhood_from_pairs(n: int, rows: np.ndarray, cols: np.ndarray) -> Neighbourhood:
    """The slot layout of ``n`` robots' neighbour sets from the unordered pairs (rows < cols)."""
    src = np.concatenate([rows, cols]).astype(int)
    dst = np.concatenate([cols, rows]).astype(int)
    order = np.lexsort((dst, src))
    src, dst = src[order], dst[order]
    counts = np.bincount(src, minlength=n)
    width = 1 + (counts.max() if n and len(src) else 0)
    slots = -np.ones((n, width), dtype=int)
    slots[:, 0] = np.arange(n)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    position_in_list = np.arange(len(src)) - starts[src] + 1
    slots[src, position_in_list] = dst
    # The slot of i in j's list: find the directed edge (j, i) in the same sorted edge list.
    keys = src * n + dst
    partner = np.searchsorted(keys, dst * n + src)
    reverse = -np.ones_like(slots)
    reverse[:, 0] = 0
    reverse[src, position_in_list] = position_in_list[partner]
    return Neighbourhood(slots=slots, reverse=reverse, counts=counts)


def limited_neighbourhood(positions: np.ndarray, comm_range: float, limit: int) -> tuple[Neighbourhood, np.ndarray]:
    """Neighbour sets Theta_i = {j != i : D_ij <= R} with at most ``limit`` members each: a pair
    is kept when each robot is among the other's ``limit`` nearest (symmetric sets). Returns
    the neighbourhood and, per robot, whether it lost a neighbour to the limit."""
    n = positions.shape[0]
    rows, cols = neighbour_pairs(positions, comm_range)
    truncated = np.zeros(n, dtype=bool)
    if len(rows):
        pairs = len(rows)
        src, dst = np.concatenate([rows, cols]), np.concatenate([cols, rows])  # edge k and k + pairs: one pair
        distance = np.linalg.norm(positions[src] - positions[dst], axis=1)
        order = np.lexsort((dst, distance, src))  # per robot, nearest first (ties by index)
        starts = np.searchsorted(src[order], np.arange(n))
        rank = np.empty(len(src), dtype=int)
        rank[order] = np.arange(len(src)) - starts[src[order]]
        within = rank < limit
        keep = within[:pairs] & within[pairs:]
        truncated = np.bincount(np.concatenate([rows[~keep], cols[~keep]]), minlength=n) > 0
        rows, cols = rows[keep], cols[keep]
    return neighbourhood_from_pairs(n, rows, cols), truncated


@dataclass(frozen=True)
class AgentBatch:
    """What B agents hold during one MPC cycle (slot 0 = the agent itself)."""

    slots: np.ndarray  # (B, M) int, -1 padding
    x0: np.ndarray  # (B, M, d) initial states of self and neighbours, x_ij(t0) = x_jj(t0)
    theta: np.ndarray  # (B, M, 2) current iterate theta_ij (warm start for the next solve)
    y: np.ndarray  # (B, M, 2) multipliers y_ij
    z: np.ndarray  # (B, M, 2) consensus values z_j as last received
    rho: float
    fixed: np.ndarray | None = None  # (B, M) bool: slots held at theta = 0 (neighbours presumed dead)
    # each agent's own obstacles this cycle: centres over the horizon (B, O, K+1, 2) and which it
    # knows (B, O); part of its local problem, never of a message (None: no obstacles)
    obstacles: tuple | None = None

    @property
    def mask(self) -> np.ndarray:
        return self.slots >= 0

    @property
    def counts(self) -> np.ndarray:
        return self.mask.sum(axis=1) - 1


@dataclass(frozen=True)
class SolveReport:
    """Per-agent outcome of one local solve (:func:`propose`)."""

    success: np.ndarray  # (B,) bool
    solve_time_s: np.ndarray  # (B,)
    status: tuple[str, ...]
    batched: bool


def start_cycle(
    slots: np.ndarray,
    received_states: np.ndarray,
    received_theta: np.ndarray,
    rho: float,
    reset: ResetRule = "zero",
    fixed: np.ndarray | None = None,
) -> AgentBatch:
    """Lines 5-8: y = 0, z = 0 (``reset="previous"``: z = the theta each neighbour applied
    last), iterate warm-started at the theta each robot applied last.

    ``received_states`` (B, M, d) and ``received_theta`` (B, M, 2) are the (x_jj(t0), theta_jj)
    messages of line 8, slot-aligned (padding rows are ignored). ``fixed`` (B, M) marks the slots
    of neighbours presumed dead: a fixed obstacle at the state given (its velocity zeroed),
    theta held at 0 (the law's velocity is zero there), outside the consensus.
    """
    mask = (slots >= 0)[..., None]
    theta = np.where(mask, received_theta, 0.0)
    states = np.where(mask, received_states, 0.0)
    if fixed is not None:
        fixed = fixed & (slots >= 0)
        theta = np.where(fixed[..., None], 0.0, theta)
        states = states.copy()
        if states.shape[-1] == 4:
            states[..., 2:][fixed] = 0.0  # a double integrator at rest
        fixed = fixed if fixed.any() else None
    zeros = np.zeros_like(theta)
    z = theta.copy() if reset == "previous" else zeros
    return AgentBatch(slots=slots, x0=states, theta=theta, y=zeros, z=z, rho=rho, fixed=fixed)


ProblemFor = Callable[[int], ParametricProblem]


def local_groups(x0, y, z, theta, counts, problem_for: ProblemFor, fixed=None, obstacles=None) -> tuple[list, list]:
    """Agents grouped by neighbour count: ([(problem, params (B_n, n_param), theta0 (B_n, 2m)[, bounds]), ...],
    [member indices, ...]) with ``params = [x0, y, z]`` of slots 0..n (the local problem's layout),
    then the agent's ``obstacles`` (centres, known) when there are any; with ``fixed`` (B, M),
    each group carries per-agent bounds (lb = ub = 0 at fixed slots)."""
    groups, members_of = [], []
    for n in np.unique(counts):
        members = np.nonzero(counts == n)[0]
        m = n + 1
        blocks = [x0[members, :m].reshape(len(members), -1), y[members, :m].reshape(len(members), -1),
                  z[members, :m].reshape(len(members), -1)]
        if obstacles is not None:
            blocks += [obstacles[0][members].reshape(len(members), -1), obstacles[1][members].reshape(len(members), -1)]
        params = np.concatenate(blocks, axis=1)
        problem = problem_for(int(n))
        group = (problem, params, theta[members, :m].reshape(len(members), -1))
        if fixed is not None:
            held = np.repeat(fixed[members, :m], 2, axis=1)
            group += ((np.where(held, 0.0, problem.lb), np.where(held, 0.0, problem.ub)),)
        groups.append(group)
        members_of.append(members)
    return groups, members_of


def propose(
    agents: AgentBatch, problem_for: ProblemFor, backend: SolverBackend
) -> tuple[AgentBatch, np.ndarray, np.ndarray, SolveReport]:
    """Line 10: solve each agent's local problem; returns (new state, theta_ij, y_ij, report).

    Agents with the same neighbour count share one NLP structure (``problem_for(n)``). A backend
    with ``solve_agents`` (the fast one) gets all agents at once, padded; otherwise the groups go
    to :func:`~curvetrack.mpc.solution.solve_groups` (one Ipopt call per group). A failed or non-finite solve keeps the agent's previous
    iterate (the warm start), so nothing bad is ever proposed or applied; it is reported.
    """
    batch = agents.theta.shape[0]
    theta = agents.theta.copy()
    success = np.zeros(batch, dtype=bool)
    times = np.zeros(batch)
    status = np.full(batch, "", dtype=object)
    batched = False
    vectorised = getattr(backend, "solve_agents", None)
    if vectorised is not None:  # all agents, padded to the widest neighbourhood, in one call
        extra = {} if agents.fixed is None else {"fixed": agents.fixed}
        if agents.obstacles is not None:
            extra["obstacles"] = agents.obstacles
        whole = vectorised(problem_for, agents.x0, agents.y, agents.z, agents.theta, agents.counts, **extra)
        members_and_results = [(np.arange(batch), whole)]
    else:
        groups, members_of = local_groups(agents.x0, agents.y, agents.z, agents.theta, agents.counts, problem_for,
                                          agents.fixed, agents.obstacles)
        members_and_results = list(zip(members_of, solve_groups(backend, groups)))
    for members, result in members_and_results:
        m = result.theta.shape[1] // 2
        good = result.success & np.all(np.isfinite(result.theta), axis=1)
        solved = result.theta.reshape(len(members), m, 2)
        theta[members[good], :m] = solved[good]
        success[members] = good
        times[members] = result.solve_time_s
        status[members] = result.status
        batched = batched or result.batched
    new = replace(agents, theta=theta)
    return new, theta, agents.y, SolveReport(success, times, tuple(status.tolist()), batched)


def consensus_mean(values: np.ndarray, multipliers: np.ndarray, mask: np.ndarray, rho: float) -> np.ndarray:
    """z = mean over valid entries of (value + multiplier / rho): (B, M, k) -> (B, k). (2.33)"""
    weights = mask[..., None].astype(float)
    total = np.sum(weights * (values + multipliers / rho), axis=1)
    return total / np.sum(weights, axis=1)


def fuse(agents: AgentBatch, received_theta: np.ndarray, received_y: np.ndarray,
         valid: np.ndarray | None = None) -> np.ndarray:
    """Line 12: z_i from the proposals (theta_ji, y_ji) received about oneself -> (B, 2); with
    ``valid`` (B, M), only those slots (and always its own, slot 0) enter the mean."""
    mask = agents.mask if valid is None else agents.mask & valid
    mask = mask.copy()
    mask[:, 0] = True
    return consensus_mean(received_theta, received_y, mask, agents.rho)


def update_duals(agents: AgentBatch, received_z: np.ndarray, arrived: np.ndarray | None = None,
                 on_loss: str = "stale") -> AgentBatch:
    """Line 14: y_ij += rho (theta_ij - z_j), keeping z_j for the next solve. With ``arrived``
    (B, M) (which z_j came; its own z_i always does), a missing z_j is replaced by the one held
    (``on_loss="stale"``) or that slot's y and z are left as they are (``"drop"``). Fixed slots
    (neighbours presumed dead) keep y = z = 0."""
    mask = agents.mask
    if agents.fixed is not None:
        mask = mask & ~agents.fixed
    if arrived is None:
        z = np.where(mask[..., None], received_z, 0.0)
        y = np.where(mask[..., None], agents.y + agents.rho * (agents.theta - z), 0.0)
        return replace(agents, y=y, z=z)
    came = arrived.copy()
    came[:, 0] = True
    came &= mask
    z = np.where(came[..., None], received_z, np.where(mask[..., None], agents.z, 0.0))
    moves = mask if on_loss == "stale" else came
    y = np.where(moves[..., None], agents.y + agents.rho * (agents.theta - z), np.where(mask[..., None], agents.y, 0.0))
    return replace(agents, y=y, z=z)


def applied_theta(agents: AgentBatch, own_z: np.ndarray, rule: ApplyRule, theta_max: float) -> np.ndarray:
    """Line 17, "apply the first control signal": theta_ii (default) or z_i, within bounds."""
    chosen = agents.theta[:, 0] if rule == "theta_ii" else own_z
    return np.clip(chosen, -theta_max, theta_max)
