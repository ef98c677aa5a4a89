"""Imperfect communication and failing robots for the distributed MPC (beyond Sec. 4.2's
assumption of perfect, synchronous messages).

The messages of one MPC cycle of Algorithm 4.1 are the state broadcast (line 8: x_jj(t0),
theta_jj to each neighbour), then per ADMM iteration the proposals (theta_ij, y_ij, i to j) and
the consensus values (z_j, j to i). :class:`SimulatedNetwork` decides, message by message,
whether each arrives:

- ``loss``: each message is dropped with this probability, independently (seeded);
- ``delay`` and ``jitter`` [s]: a message's latency is uniform in [delay - jitter, delay +
  jitter] (clipped at 0; the reading of Linux netem's ``delay D J``); the rounds are
  synchronous, so a message later than ``round_deadline`` counts as lost (default: the cycle
  dt shared by its 2 n_max + 1 rounds);
- ``on_loss``: what the receiver does without a message — ``"stale"``: use the last value
  received from that neighbour in this cycle (a proposal: none yet this cycle -> as "drop"; a
  z_j: the one it holds, as reset at the cycle start) — or ``"drop"``: leave that neighbour out
  of the fusion z_i = mean(...) and out of that dual update (y_ij and z_j unchanged);
- ``timeout``: after this many whole cycles in which nothing arrived from a neighbour within
  range, it is presumed dead: a fixed obstacle at its last known state (velocity zeroed),
  theta held at 0 (the law's velocity vanishes), outside the consensus, until a message from
  it arrives again;
- ``positions``: where a robot's knowledge of its neighbours' states comes from: "messages"
  (the state broadcasts: a lost one leaves the last received, a neighbour not heard from since
  it came within range is not in the problem) or "sensed" (measured by the robot itself each cycle, e.g. on-board
  ranging: exact, while theta_jj still comes by message);
- ``sense_stopped``: a stopped robot (its agent crashed) within range is seen by the robots'
  range sensors each cycle (its measured state, a fixed obstacle once presumed dead), so that a
  robot that comes within range only after the crash still avoids it (true, the default), or is
  known only from its last message (false: the rule before, under which such a robot was run into);
- ``stale_states``: a state received k cycles ago is "predict"-ed forward k dt by the
  neighbour's closed-loop model under the theta_jj of the same message (what the MPC would
  predict for it), or "hold" (used as received).

Links are the simulator's truth: a message can pass between robots within range R (of their
true positions, with the ``max_neighbours`` limit); which of them a robot treats as neighbours
is its own knowledge (above), so neighbour sets may be one-sided — a message to a robot that
does not count the sender as a neighbour is received (it shows the sender alive) but not used.

Faults (:class:`Fault`) take effect at the first cycle that starts at or after ``at``:
``"crash"`` (the agent stops computing and sending; its robot stops where it is), ``"silent"``
(it computes and sends, nothing it sends arrives), ``"stuck"`` (its robot stops moving; its agent
keeps computing and talking), ``"slow"`` (its computation takes ``factor`` times longer: in
process each of its ADMM messages leaves ``factor`` times later in the round schedule, so
that synchronous rounds miss it and asynchronous ones take it late; in the swarm the agent
really sleeps). The bookkeeping is per ordered pair of robots (dense N x N), which
is what a simulator of tens to hundreds of robots needs; a robot's own process (one row) keeps
one row of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal, Optional, Sequence

import numpy as np
from pydantic import Field, model_validator

from curvetrack.admm.agent import Neighbourhood, limited_neighbourhood
from curvetrack.params import Int, NonNegativeFloat, Params, PositiveFloat

__all__ = ["NetworkSettings", "Fault", "FaultSchedule", "SimulatedNetwork", "PerfectLinks", "Links", "CycleView",
           "directed_neighbourhood", "LossRule", "FAULT_KINDS", "network_for"]

LossRule = Literal["stale", "drop"]
FaultKind = Literal["crash", "silent", "stuck", "slow"]
FAULT_KINDS = ("crash", "silent", "stuck", "slow")


class NetworkSettings(Params):
    """``[network]``: the communication model (see the module docstring for each key)."""

    loss: Annotated[float, Field(strict=True, ge=0.0, le=1.0, allow_inf_nan=False)] = 0.0
    delay: NonNegativeFloat = 0.0
    jitter: NonNegativeFloat = 0.0
    round_deadline: Optional[PositiveFloat] = None  # s; default dt / (2 admm_iterations + 1)
    on_loss: LossRule = "stale"
    timeout: Int(ge=1, le=1000) = 3
    seed: Optional[Int(ge=0)] = None  # default: from the scenario's seed
    positions: Literal["messages", "sensed"] = "messages"
    sense_stopped: bool = True
    stale_states: Literal["predict", "hold"] = "predict"

    @property
    def perfect(self) -> bool:
        """No message is ever lost (and nothing is presumed dead without a fault)."""
        return self.loss == 0.0 and self.delay + self.jitter == 0.0


class Fault(Params):
    """``[[fault]]``: robot ``robot`` (0-based) fails at time ``at`` [s] in the way ``kind``."""

    robot: Int(ge=0)
    at: NonNegativeFloat
    kind: FaultKind
    factor: Optional[Annotated[float, Field(strict=False, gt=1.0, le=1000.0, allow_inf_nan=False)]] = None

    @model_validator(mode="after")
    def _factor(self):
        if self.kind == "slow" and self.factor is None:
            raise ValueError('factor: a "slow" fault needs its factor (> 1: how many times longer its computation takes)')
        if self.kind != "slow" and self.factor is not None:
            raise ValueError(f'factor: only a "slow" fault has one (this one is "{self.kind}")')
        return self


class FaultSchedule:
    """Which of ``count`` robots are failed, and how, at a time (``faults`` of robots that
    exist: the scenario's validation refuses the others, ``fault.robot``)."""

    def __init__(self, faults: Sequence[Fault], count: int):
        self.faults, self.count = tuple(faults), int(count)

    def active(self, kind: str, t: float) -> np.ndarray:
        """(N,) bool: robots with a fault of ``kind`` that has begun by ``t`` (to round-off)."""
        out = np.zeros(self.count, dtype=bool)
        for fault in self.faults:
            if fault.kind == kind and fault.at <= t + 1e-9:
                out[fault.robot] = True
        return out

    def factor(self, t: float) -> np.ndarray:
        """(N,) how many times longer each robot's computation takes at ``t`` (1: not slow)."""
        out = np.ones(self.count)
        for fault in self.faults:
            if fault.kind == "slow" and fault.at <= t + 1e-9:
                out[fault.robot] = max(out[fault.robot], float(fault.factor))
        return out

    def stopped(self, t: float) -> np.ndarray:
        """Robots whose body does not move at ``t``: crashed or stuck."""
        return self.active("crash", t) | self.active("stuck", t)


def directed_neighbourhood(members: np.ndarray, partners: np.ndarray) -> Neighbourhood:
    """Slot layout of one-sided neighbour sets: ``members[i, j]`` — j is in i's problem;
    ``partners[i, j]`` — and i exchanges ADMM messages with it (a member not presumed dead).
    ``reverse[i, s]`` is i's slot in the list of j = slots[i, s] when i is a partner of j,
    else -1 (a message i sends there is not used)."""
    n = members.shape[0]
    members = members & ~np.eye(n, dtype=bool)
    counts = members.sum(axis=1)
    width = 1 + (int(counts.max()) if n else 0)
    position = np.cumsum(members, axis=1)  # slot of j in i's list (1-based) where members[i, j]
    slots = -np.ones((n, width), dtype=int)
    slots[:, 0] = np.arange(n)
    rows, cols = np.nonzero(members)
    slots[rows, position[rows, cols]] = cols
    reverse = -np.ones_like(slots)
    reverse[:, 0] = 0
    both = partners[cols, rows] & members[cols, rows]
    reverse[rows[both], position[rows, cols][both]] = position[cols[both], rows[both]]
    return Neighbourhood(slots=slots, reverse=reverse, counts=counts)


@dataclass(frozen=True)
class CycleView:
    """What the B agents a process runs know at the start of a cycle: their neighbour sets
    ``nb`` (slot 0 is the agent; one-sided in general), the ``fixed`` slots (presumed dead),
    slot-aligned states ``x0`` and warm starts ``theta0``, which agents compute (``computing``:
    not crashed), each state's ``age`` in cycles and who lost a neighbour to ``max_neighbours``."""

    nb: Neighbourhood
    fixed: Optional[np.ndarray]  # (B, M) bool, None: none
    x0: np.ndarray  # (B, M, d)
    theta0: np.ndarray  # (B, M, 2)
    computing: np.ndarray  # (B,) bool
    age: np.ndarray  # (B, M) int: cycles since the state in x0 was received (0: this cycle)
    truncated: np.ndarray  # (B,) bool

    @property
    def partner(self) -> np.ndarray:
        """(B, M): slots an agent sends ADMM messages to (its neighbours not presumed dead)."""
        out = self.nb.mask.copy() if self.fixed is None else self.nb.mask & ~self.fixed
        out[:, 0] = False
        return out & self.computing[:, None]


class Links:
    """How the agents of one process get their neighbours' messages (the interface the
    controller's distributed cycle calls; implementations: :class:`PerfectLinks`,
    :class:`SimulatedNetwork`, and :class:`curvetrack.swarm.links.ZenohLinks`, one robot
    over Zenoh). ``rows``: the robots whose agents this process runs (None: all);
    ``on_loss``: the rule for missing values (None: nothing is ever missing); ``asynchronous``:
    :meth:`proposals` and :meth:`consensus` never wait, they return the latest values received
    (none older than the staleness bound), and a slot with none is left as it is."""

    rows: Optional[np.ndarray] = None
    on_loss: Optional[str] = None
    stale_states: str = "hold"
    asynchronous: bool = False  # asynchronous ADMM: each round returns the latest values, at most `staleness` old

    def begin(self, cycle: int, measured: np.ndarray, theta: np.ndarray, comm_range: float,
              max_neighbours: int) -> CycleView:  # pragma: no cover - interface
        """The state broadcast (line 8) and the neighbour sets: ``measured`` (B, d) and ``theta``
        (B, 2) are the rows' own."""
        raise NotImplementedError

    def proposals(self, view: CycleView, theta: np.ndarray, y: np.ndarray, iteration: int):  # pragma: no cover
        """Send theta_ij, y_ij (B, M, 2) to the partners; (theta_ji, y_ji, arrived (B, M) or None)."""
        raise NotImplementedError

    def consensus(self, view: CycleView, z: np.ndarray, iteration: int):  # pragma: no cover
        """Send z_i (B, 2) to the partners; (z_j (B, M, 2) slot-aligned, arrived (B, M) or None)."""
        raise NotImplementedError

    def end(self) -> None:
        """After the cycle."""


class PerfectLinks(Links):
    """Sec. 4.2's network: every message arrives, in its round (all agents in this process,
    messages routed by array gathers over symmetric neighbour sets)."""

    def begin(self, cycle, measured, theta, comm_range, max_neighbours):
        nb, truncated = limited_neighbourhood(measured[:, :2], comm_range, max_neighbours)
        n = measured.shape[0]
        return CycleView(nb, None, nb.gather(measured), nb.gather(theta), np.ones(n, dtype=bool),
                         np.zeros(nb.slots.shape, dtype=int), truncated)

    def proposals(self, view, theta, y, iteration):
        return view.nb.route(theta), view.nb.route(y), None

    def consensus(self, view, z, iteration):
        return view.nb.gather(z), None


class SimulatedNetwork(Links):
    """The message-level model of one run (module docstring), all agents in this process:
    :meth:`begin` at each cycle, :meth:`proposals` and :meth:`consensus` in each ADMM
    iteration (each message through :meth:`transmit`), :meth:`end` after the cycle."""

    def __init__(self, settings: NetworkSettings, count: int, dt: float, iterations: int, faults: Sequence[Fault] = (),
                 seed: int = 0, synchrony: str = "sync", staleness: int = 2):
        self.settings, self.count, self.dt = settings, int(count), float(dt)
        self.asynchronous, self.staleness = synchrony == "async", int(staleness)
        self._factor = np.ones(int(count))
        self._history: dict = {"prop": [], "z": []}  # async: per iteration, what was sent and when it arrives
        self.oldest_used = 0  # async: the largest age [iterations] of a value that entered an update
        self.on_loss, self.stale_states = settings.on_loss, settings.stale_states
        self.faults = FaultSchedule(faults, count)
        self.deadline = settings.round_deadline if settings.round_deadline is not None else dt / (2 * iterations + 1)
        self.period = 2 * self.deadline  # one ADMM iteration: a proposals round and a z round
        self.rng = np.random.default_rng([settings.seed if settings.seed is not None else seed, 0x4E7])
        n = self.count
        self.known = np.zeros((n, n), dtype=bool)  # i holds a state of j
        self.held_state: Optional[np.ndarray] = None  # (N, N, d)
        self.held_theta = np.zeros((n, n, 2))
        self.held_cycle = np.zeros((n, n), dtype=np.int64)  # the cycle the held state was received in
        self.silence = np.zeros((n, n), dtype=int)  # whole cycles within range without a message from j
        self.heard = np.zeros((n, n), dtype=bool)  # this cycle: something from j arrived at i
        self.presumed_dead_at = np.full(n, np.nan)  # first time any neighbour presumed the robot dead
        self.sent = np.zeros(n, dtype=np.int64)
        self.lost = np.zeros(n, dtype=np.int64)
        self.lost_per_cycle: list[np.ndarray] = []
        self.sent_per_cycle: list[int] = []
        self._sent_at_begin = 0
        self._lost_now = np.zeros(n, dtype=np.int64)
        self._silent = np.zeros(n, dtype=bool)
        self._links = np.zeros((n, n), dtype=bool)

    # -- one batch of messages -------------------------------------------------------------------
    def transmit(self, sender: np.ndarray, receiver: np.ndarray, iteration: Optional[int] = None) -> np.ndarray:
        """Messages sender[k] -> receiver[k]: (K,) bool, which arrived (and in time). In an ADMM
        round (``iteration`` given) a slow sender's message leaves ``factor`` times later than
        its round closes: lost to a synchronous round."""
        arrival = self._arrival(sender, receiver, iteration)
        arrived = np.isfinite(arrival)
        if len(arrival) and (not self.asynchronous or iteration is None):  # a round takes what is in by its deadline
            arrived &= arrival <= self.deadline
        sender, receiver = np.asarray(sender, dtype=int), np.asarray(receiver, dtype=int)
        self._lost_now += np.bincount(sender[~arrived], minlength=self.count)
        self.heard[receiver[arrived], sender[arrived]] = True
        return arrived

    def _arrival(self, sender, receiver, iteration: Optional[int]) -> np.ndarray:
        """When each message sender[k] -> receiver[k] arrives [s after the cycle's start; inf:
        dropped]: sent at the end of the sender's iteration (its slowness included), plus the
        latency; counted as sent."""
        sender = np.asarray(sender, dtype=int)
        k = len(sender)
        if k == 0:
            return np.zeros(0)
        s = self.settings
        # an ADMM message leaves at the end of its sender's iteration; the synchronous schedule counts
        # from its round's close, so only a slow sender's lateness remains there
        late = self._factor[sender] - (0.0 if self.asynchronous else 1.0)
        sent_at = np.zeros(k) if iteration is None else (iteration + 1) * self.period * late
        dropped = self._silent[sender].copy()
        if s.loss > 0:
            dropped |= self.rng.random(k) < s.loss
        arrival = sent_at.copy()
        if s.delay > 0 or s.jitter > 0:
            arrival += np.maximum(s.delay + s.jitter * self.rng.uniform(-1.0, 1.0, k), 0.0)
        arrival[dropped] = np.inf
        self.sent += np.bincount(sender, minlength=self.count)
        return arrival

    def transmit_slots(self, nb: Neighbourhood, writes: np.ndarray, towards: bool = True,
                       iteration: Optional[int] = None) -> np.ndarray:
        """Per-slot messages: ``towards`` — agent i writes to slots[i, s] where ``writes[i, s]``;
        else agent i receives from slots[i, s]. (N, M) bool: which arrived."""
        rows, cols = np.nonzero(writes)
        other = nb.slots[rows, cols]
        ok = self.transmit(rows, other, iteration) if towards else self.transmit(other, rows, iteration)
        out = np.zeros(writes.shape, dtype=bool)
        out[rows[ok], cols[ok]] = True
        return out

    def _latest(self, kind: str, nb: Neighbourhood, writes: np.ndarray, values: tuple, iteration: int,
                towards: bool) -> tuple[tuple, np.ndarray]:
        """Asynchronous ADMM: this iteration's messages sent (``values`` per slot, as
        :meth:`transmit_slots`), then what each agent has at the end of its iteration: the
        latest message of each slot (reader's layout when ``towards``), sent at most
        ``staleness`` of the sender's iterations ago; (values, arrived (N, M))."""
        rows, cols = np.nonzero(writes)
        other = nb.slots[rows, cols]
        sender, receiver = (rows, other) if towards else (other, rows)
        arrival = np.full(writes.shape, np.inf)
        arrival[rows, cols] = self._arrival(sender, receiver, iteration)
        history = self._history[kind]
        history.append((tuple(np.array(v, copy=True) for v in values), arrival))
        reader = np.where(nb.mask, nb.slots, 0) if towards else np.arange(writes.shape[0])[:, None]
        now = (iteration + 1) * self.period * self._factor[reader]  # when each message's reader looks
        got = tuple(np.zeros_like(np.asarray(v)) for v in values)
        came = np.zeros(writes.shape, dtype=bool)
        for c in range(max(0, iteration - self.staleness), iteration + 1):  # oldest first: the latest wins
            (sent, when) = history[c]
            fresh = np.isfinite(when) & (when <= now)
            if towards:
                parts = [nb.deliver(v, fresh) for v in sent]
                arrived = parts[0][1]
                got = tuple(np.where(arrived.reshape(arrived.shape + (1,) * (g.ndim - 2)), p[0], g)
                            for p, g in zip(parts, got))
            else:
                arrived = fresh
                got = tuple(np.where(arrived.reshape(arrived.shape + (1,) * (g.ndim - 2)), v, g) for v, g in zip(sent, got))
            if arrived.any():
                self.oldest_used = max(self.oldest_used, iteration - c)
            came |= arrived
        heard_rows, heard_cols = np.nonzero(came)
        who = nb.slots[heard_rows, heard_cols]
        keep = who >= 0
        self.heard[heard_rows[keep], who[keep]] = True
        self._lost_now += np.bincount(sender[~np.isfinite(arrival[rows, cols])], minlength=self.count)
        return got, came

    # -- a cycle ---------------------------------------------------------------------------------
    def begin(self, cycle, measured, theta, comm_range, max_neighbours) -> CycleView:
        """The state broadcast over the links (true range, the ``max_neighbours`` limit), then
        each robot's neighbour set."""
        links, truncated = limited_neighbourhood(measured[:, :2], comm_range, max_neighbours)
        t = cycle * self.dt
        n, d = self.count, measured.shape[1]
        if self.held_state is None:
            self.held_state = np.zeros((n, n, d))
        crashed = self.faults.active("crash", t)
        self._silent = self.faults.active("silent", t)
        self._factor = self.faults.factor(t)
        self._history = {"prop": [], "z": []}
        self.heard[:] = False
        self._sent_at_begin = int(self.sent.sum())
        self._lost_now = np.zeros(n, dtype=np.int64)
        link = np.zeros((n, n), dtype=bool)
        rows, cols = np.nonzero(links.mask[:, 1:])
        link[rows, links.slots[rows, cols + 1]] = True
        self._links = link
        self.known &= link  # a robot out of range is forgotten: its state must come again
        # line 8: every robot that computes broadcasts (x_jj, theta_jj) to the robots in range
        receiver, sender = np.nonzero(link & ~crashed[None, :])
        arrived = self.transmit(sender, receiver)
        got_r, got_s = receiver[arrived], sender[arrived]
        self.held_theta[got_r, got_s] = theta[got_s]
        if self.settings.positions == "sensed":
            got_r, got_s = np.nonzero(link)
        elif self.settings.sense_stopped and crashed.any():  # a stopped body within range is seen
            seen_r, seen_s = np.nonzero(link & crashed[None, :])
            got_r, got_s = np.concatenate([got_r, seen_r]), np.concatenate([got_s, seen_s])
        self.held_state[got_r, got_s] = measured[got_s]
        self.held_cycle[got_r, got_s] = cycle
        self.known[got_r, got_s] = True
        silence = np.where(self.heard, 0, self.silence)
        dead = link & self.known & (silence >= self.settings.timeout) & ~crashed[:, None]
        newly = dead.any(axis=0) & np.isnan(self.presumed_dead_at)
        self.presumed_dead_at[newly] = t
        members = link & self.known & ~crashed[:, None]
        nb = directed_neighbourhood(members, members & ~dead)
        valid = nb.mask
        other = np.where(valid, nb.slots, 0)
        me = np.arange(n)[:, None]
        x0 = np.where(valid[..., None], self.held_state[me, other], 0.0)
        theta0 = np.where(valid[..., None], self.held_theta[me, other], 0.0)
        x0[:, 0], theta0[:, 0] = measured, theta  # its own state and theta
        fixed = valid & dead[me, other]
        fixed[:, 0] = False
        age = np.where(valid & ~fixed, cycle - self.held_cycle[me, other], 0)
        age[:, 0] = 0
        return CycleView(nb, fixed, x0, theta0, ~crashed, age, truncated)

    def proposals(self, view, theta, y, iteration):
        if self.asynchronous:
            own = np.zeros(view.nb.slots.shape, dtype=bool)
            own[:, 0] = True
            (incoming_theta, incoming_y), arrived = self._latest("prop", view.nb, view.partner, (theta, y), iteration,
                                                                 towards=True)
            own_theta, own_y = view.nb.deliver(theta, own)[0], view.nb.deliver(y, own)[0]
            incoming_theta[:, 0], incoming_y[:, 0], arrived[:, 0] = own_theta[:, 0], own_y[:, 0], True
            return incoming_theta, incoming_y, arrived
        delivered = self.transmit_slots(view.nb, view.partner, iteration=iteration)  # theta_ij, y_ij: i -> j
        delivered[:, 0] = True  # its own, to itself
        incoming_theta, arrived = view.nb.deliver(theta, delivered)
        return incoming_theta, view.nb.deliver(y, delivered)[0], arrived

    def consensus(self, view, z, iteration):
        nb = view.nb
        hears = view.partner & (nb.reverse >= 0)  # z_j comes from j when i is j's partner too
        hears &= view.computing[np.where(nb.mask, nb.slots, 0)]
        if self.asynchronous:
            (received,), came = self._latest("z", nb, hears, (nb.gather(z),), iteration, towards=False)
            received[:, 0] = z
            return received, came
        return nb.gather(z), self.transmit_slots(nb, hears, towards=False, iteration=iteration)

    def end(self) -> None:
        """After the cycle: silence per pair within range, and the cycle's lost messages."""
        self.silence = np.where(self._links, np.where(self.heard, 0, self.silence + 1), 0)
        self.lost += self._lost_now
        self.lost_per_cycle.append(self._lost_now.copy())
        self.sent_per_cycle.append(int(self.sent.sum()) - self._sent_at_begin)


def network_for(settings: Optional[NetworkSettings], faults: Sequence[Fault], count: int, dt: float, iterations: int,
                seed: int = 0, synchrony: str = "sync", staleness: int = 2) -> Optional[SimulatedNetwork]:
    """The simulated network of a run, or None when every message arrives and nothing fails (the
    perfect path: no per-pair bookkeeping, the same theta as a network that loses nothing; with
    no delay and no slow robot, asynchronous ADMM receives every value in its iteration, as the
    synchronous one does)."""
    if not faults and (settings is None or settings.perfect):
        return None
    return SimulatedNetwork(settings or NetworkSettings(), count, dt, iterations, faults, seed, synchrony, staleness)
