"""Robot i's messages over Zenoh: the :class:`~curvetrack.admm.network.Links` that the
controller's distributed cycle calls, for one robot in its own process (B = 1).

What robot i knows of each other robot — its last state and theta, when it came, how many
cycles it has been silent, whether it is alive (its liveliness token) — is kept here, per
neighbour, with the rules of the in-process model (docs/explanation/network.md): states from the state
broadcasts (a stale one predicted forward by the controller), a robot out of range forgotten,
a neighbour presumed dead after ``timeout`` silent cycles — or at once when its liveliness
token goes, which is what Zenoh adds — and then avoided as a fixed obstacle. The world's
``State`` says which robots are in radio range (the broadcast goes to them only) and what the
robot's sensors see (``network.positions = "sensed"``, stopped robots). The rounds are
synchronous: each waits for the messages it expects until all are in or its deadline passes
(at real time on a schedule from the world's start of the cycle, docs/explanation/swarm.md; ``round_wait``
as fast as the agents answer). With ``mpc.synchrony = "async"`` an agent never waits for an ADMM
round: one ``Iterate`` per neighbour and iteration, the newest received of each used when it is
at most ``staleness`` iterations old (docs/explanation/asynchronous.md). A ``"slow"`` fault
sleeps ``factor - 1`` times each computation between rounds.
Injected loss (``network.loss``, a ``"silent"`` fault) drops messages at the sender.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from curvetrack.admm.agent import Neighbourhood
from curvetrack.admm.network import CycleView, FaultSchedule, Links, NetworkSettings
from curvetrack.swarm.bus import Inbox, Keys, put
from curvetrack.swarm.messages import Broadcast, Consensus, Iterate, Lost, NotPartner, Proposal, decode

__all__ = ["ZenohLinks", "LinkStats"]

DEBUG = bool(os.environ.get("CURVETRACK_DEBUG"))

# The default schedule's shares of a cycle: the state broadcast (every agent sends to every other
# at once, n - 1 messages each), a proposals round (it includes the neighbours' local solves) and
# a z round. Measured as fast as the agents answer (12 agents, two cores): the rounds close at 13 ms,
# then about 5 and 3 ms apart (docs/explanation/swarm.md).
SCHEDULE_WEIGHTS = {"bcast": 4.0, "prop": 2.0, "z": 1.0}
SCHEDULE_SHARE = 0.85  # of the cycle, for the rounds; the rest is for theta to reach the world


@dataclass
class LinkStats:
    """One agent's message counts and round latencies."""

    sent: int = 0
    lost: int = 0  # dropped at the sender by injected loss or a silent fault
    received: int = 0
    missing: int = 0  # expected in a round, not there at its deadline
    late: int = 0  # arrived after its round had closed
    bytes_sent: int = 0
    round_ms: list = field(default_factory=list)
    closed_ms: dict = field(default_factory=dict)  # round index -> [ms after the cycle's start when it closed]
    presumed_dead: dict = field(default_factory=dict)  # robot -> first cycle this agent presumed it dead
    oldest_used: int = 0  # asynchronous ADMM: the largest age [the sender's iterations] of a value used
    sent_cycle: int = 0
    lost_cycle: int = 0

    def report(self) -> dict:
        rounds = np.asarray(self.round_ms, dtype=float)
        latency = {key: (float(f(rounds)) if len(rounds) else None)
                   for key, f in (("median", np.median), ("p95", lambda a: np.percentile(a, 95)), ("max", np.max))}
        return {"sent": self.sent, "received": self.received, "lost": self.lost, "missing": self.missing,
                "late": self.late, "bytes_sent": self.bytes_sent, "round_latency_ms": latency,
                "round_closed_ms": {str(r): float(np.median(v)) for r, v in sorted(self.closed_ms.items())},
                "presumed_dead": {str(k): v for k, v in sorted(self.presumed_dead.items())},
                "oldest_value_used_iterations": self.oldest_used}


class ZenohLinks(Links):
    """Robot ``robot``'s links in a run of ``count`` robots (see the module docstring)."""

    def __init__(self, session, keys: Keys, inbox: Inbox, robot: int, count: int, state_dim: int,
                 settings: NetworkSettings, dt: float, iterations: int, faults=(), seed: int = 0, pace: float = 0.0,
                 round_wait: float = 2.0, alive: Callable[[], set] = lambda: set(), synchrony: str = "sync",
                 staleness: int = 2):
        self.session, self.keys, self.inbox = session, keys, inbox
        self.robot, self.count, self.d = int(robot), int(count), int(state_dim)
        self.rows = np.array([self.robot])
        self.settings, self.on_loss, self.stale_states = settings, settings.on_loss, settings.stale_states
        self.dt, self.pace, self.round_wait = float(dt), float(pace), float(round_wait)
        # At real time the rounds keep a schedule: round r (0: the state broadcast, 1 + 2n and 2 + 2n:
        # iteration n's proposals and z) closes at closes[r] after the cycle's start, so a quick
        # round leaves its time to the next. With network.round_deadline given, closes[r] =
        # (r + 1) deadlines. By default SCHEDULE_SHARE of the cycle is shared among the rounds by
        # their work, SCHEDULE_WEIGHTS, leaving the rest for theta to reach the world in time.
        rounds = 2 * iterations + 1
        if settings.round_deadline is not None:
            weights = np.ones(rounds)
            budget = settings.round_deadline * rounds
        else:
            weights = np.array([SCHEDULE_WEIGHTS["bcast"]] + [SCHEDULE_WEIGHTS["prop"], SCHEDULE_WEIGHTS["z"]] * iterations)
            budget = SCHEDULE_SHARE * dt
        self.closes = np.cumsum(weights) / weights.sum() * budget / (pace if pace > 0 else 1.0)  # wall s
        self.deadline = round_wait  # as fast as the agents answer: wall seconds a round waits
        self._cycle_start = time.monotonic()
        self.cycle_start: Optional[float] = None  # when the world began this cycle, on this clock (the agent sets it)
        self.faults = FaultSchedule(faults, count)
        self.rng = np.random.default_rng([settings.seed if settings.seed is not None else seed, 0x4E7, self.robot])
        self.alive = alive
        self.cycle = 0  # the world's cycle, set by the agent before each step
        self.reach: Optional[np.ndarray] = None  # the robots in radio range this cycle (the world's State)
        self.sensed: Optional[tuple] = None  # what the sensors see: (robots, stopped, states)
        self._stopped: set[int] = set()
        n = self.count
        self.known = np.zeros(n, dtype=bool)
        self.held_state = np.zeros((n, self.d))
        self.held_theta = np.zeros((n, 2))
        self.held_cycle = np.zeros(n, dtype=np.int64)
        self.silence = np.zeros(n, dtype=int)
        self.heard = np.zeros(n, dtype=bool)
        self.linked = np.zeros(n, dtype=bool)
        self.stats = LinkStats()
        self.asynchronous, self.staleness = synchrony == "async", int(staleness)
        self._factor = 1.0  # a "slow" fault: the computation between two calls takes this many times longer
        self._mark = time.perf_counter()
        self._outgoing: Optional[tuple] = None  # async: this iteration's (theta_ij, y_ij), sent with z_i
        self._previous_end = -np.inf  # async: when the last cycle ended (a message since then is a sign of life)
        self._silent = False
        self._absent: set[int] = set()  # robots that said they do not count this one as a partner, this cycle
        # one-sided neighbour sets come only from loss and faults: then say so to the others
        self._one_sided = settings.loss > 0 or bool(self.faults.faults)

    # -- messages --------------------------------------------------------------------------------
    def _send(self, key: str, message) -> None:
        self.stats.sent += 1
        self.stats.sent_cycle += 1
        dropped = self._silent or (self.settings.loss > 0 and self.rng.random() < self.settings.loss)
        if dropped:
            self.stats.lost += 1
            self.stats.lost_cycle += 1
            if self.pace == 0 and not self.asynchronous:  # announced, so that nobody waits for it (messages.Lost)
                put(self.session, key, Lost())
            return
        self.stats.bytes_sent += put(self.session, key, message)

    def _round(self, kind: str, n: Optional[int], senders) -> dict:
        """Wait for ``kind`` messages of this cycle (and iteration n) from ``senders``: {sender:
        message} for those that came (a dropped one counts as not come)."""
        began = time.monotonic()
        index = 0 if kind == "bcast" else (1 if kind == "prop" else 2) + 2 * n
        closes = self._cycle_start + self.closes[index] if self.pace > 0 else began + self.deadline
        if self.asynchronous and self.pace == 0:
            closes = began  # as fast as the agents answer, an asynchronous agent never waits: what is in now
        senders = [int(j) for j in senders if int(j) not in self._absent]
        wanted = {(kind, self.cycle, n, j) for j in senders}
        alive_now = self.alive()
        got = self.inbox.wait(wanted, closes, also=lambda: not set(senders).issubset(self.alive()))
        self.stats.round_ms.append(1e3 * (time.monotonic() - began))
        self.stats.closed_ms.setdefault(index, []).append(1e3 * (time.monotonic() - self._cycle_start))
        if DEBUG and time.monotonic() - began > 0.5:  # CURVETRACK_DEBUG=1: rounds that waited long
            missing = sorted(j for j in senders if (kind, self.cycle, n, j) not in got)
            print(f"agent {self.robot}: {kind} k={self.cycle} n={n} waited {time.monotonic() - began:.2f} s for {missing}",
                  flush=True)
        out = {}
        for (_, _, _, j), payload in got.items():
            message = decode(payload)
            # a sign of life is a message with data: not a dropped one, not a marker (which is
            # bookkeeping of one-sided sets, sent even by a silent robot)
            self.heard[j] = self.heard[j] or not isinstance(message, (Lost, NotPartner))
            if isinstance(message, NotPartner):
                self._absent.add(j)
            elif not isinstance(message, Lost):
                out[j] = message
        self.stats.received += len(got)
        self.stats.missing += sum(1 for j in senders if (kind, self.cycle, n, j) not in got and j in alive_now)
        if kind == "prop" and n == 0:  # markers of those this robot does not count, if any came early
            for j in list(self._reach_alive() - set(senders) - {self.robot}):
                early = self.inbox.take((kind, self.cycle, n, j))
                if early is not None and isinstance(decode(early), NotPartner):
                    self._absent.add(j)
        return out

    # -- the cycle -------------------------------------------------------------------------------
    def begin(self, cycle, measured, theta, comm_range, max_neighbours) -> CycleView:
        k, i, t = self.cycle, self.robot, self.cycle * self.dt
        self._cycle_start = self.cycle_start if self.cycle_start is not None else time.monotonic()
        self.stats.late += self.inbox.late(k)
        self.stats.sent_cycle = self.stats.lost_cycle = 0
        self._silent = bool(self.faults.active("silent", t)[i])
        self._factor = float(self.faults.factor(t)[i])
        self.heard[:] = False
        self._absent = set()
        own = np.asarray(measured, dtype=float)[0]
        alive = self.alive() - {i}
        reach = self.reach if self.reach is not None else np.array(sorted(alive), dtype=int)
        self.known &= self._in(reach)  # a robot out of range is forgotten: its state must come again
        self._exchange_states(own, theta[0], [int(j) for j in reach if int(j) in alive])
        self._sense()
        neighbours = reach[self.known[reach]] if len(reach) else reach
        self.linked = self._in(neighbours)
        dead = self._presumed_dead(alive - self._stopped)
        self._mark = time.perf_counter()
        return self._view(own, theta[0], np.sort(neighbours), dead, False)

    def _slow(self) -> None:
        """A ``"slow"`` fault: the computation since the last message round took ``factor`` times
        longer (the agent sleeps the difference, as a slower processor would leave it waiting)."""
        if self._factor > 1.0:
            time.sleep((self._factor - 1.0) * (time.perf_counter() - self._mark))

    def _in(self, robots) -> np.ndarray:
        out = np.zeros(self.count, dtype=bool)
        out[np.asarray(robots, dtype=int)] = True
        return out

    def _exchange_states(self, own: np.ndarray, theta_own: np.ndarray, others: list[int]) -> None:
        """Line 8: (x_ii, theta_ii) to every live robot in radio range, and theirs held."""
        k, i = self.cycle, self.robot
        for j in others:
            self._send(self.keys.bcast(k, i, j), Broadcast(own, theta_own))
        for j, message in self._round("bcast", None, others).items():
            self.held_state[j], self.held_theta[j] = message.state, message.theta
            self.held_cycle[j], self.known[j] = k, True

    def _sense(self) -> None:
        """What the robot's sensors see this cycle (the world's State: every robot in range with
        ``network.positions = "sensed"``, else the stopped ones): their measured states, held."""
        self._stopped = set()
        if self.sensed is None:
            return
        robots, stopped, states = self.sensed
        for j, halted, state in zip(robots.tolist(), stopped.tolist(), states):
            self.held_state[j], self.held_cycle[j], self.known[j] = state, self.cycle, True
            if halted:
                self._stopped.add(int(j))

    def _presumed_dead(self, alive: set[int]) -> np.ndarray:
        """Linked robots silent for ``timeout`` cycles, or whose liveliness token is gone."""
        silence = np.where(self.heard, 0, self.silence)
        gone = np.ones(self.count, dtype=bool)
        gone[list(alive)] = False
        dead = self.linked & ((silence >= self.settings.timeout) | gone)
        for j in np.nonzero(dead)[0]:
            self.stats.presumed_dead.setdefault(int(j), round(self.cycle * self.dt, 9))
        return dead

    def _view(self, own, theta_own, neighbours, dead, truncated: bool) -> CycleView:
        """Robot i's one-row cycle view: itself in slot 0, its neighbours after it (the dead fixed)."""
        i, k = self.robot, self.cycle
        m = 1 + len(neighbours)
        slots = np.concatenate([[i], neighbours])[None, :]
        reverse = -np.ones_like(slots)
        reverse[0, 0] = 0
        nb = Neighbourhood(slots=slots, reverse=reverse, counts=np.array([len(neighbours)]))
        x0 = np.zeros((1, m, self.d))
        theta0 = np.zeros((1, m, 2))
        x0[0, 0], theta0[0, 0] = own, theta_own
        x0[0, 1:], theta0[0, 1:] = self.held_state[neighbours], self.held_theta[neighbours]
        fixed = np.concatenate([[False], dead[neighbours]])[None, :]
        age = np.concatenate([[0], np.where(dead[neighbours], 0, k - self.held_cycle[neighbours])])[None, :]
        return CycleView(nb, fixed, x0, theta0, np.array([True]), age, np.array([truncated]))

    def time_left(self) -> Optional[float]:
        """Asynchronous ADMM at real time: the seconds left of this cycle's share for the ADMM
        iterations (the time budget that keeps a late or slow agent's theta within its cycle);
        None otherwise."""
        if not self.asynchronous or self.pace <= 0:
            return None
        slot = self.closes[-1] - (self.closes[-3] if len(self.closes) >= 3 else 0.0)  # one iteration's share
        # half an iteration of slack: an iteration on the clock ends exactly at its slot's end
        start = self.cycle_start if self.cycle_start is not None else time.monotonic()  # this cycle's (the agent's)
        return start + self.closes[-1] + 0.5 * slot - time.monotonic()

    def _reach_alive(self) -> set[int]:
        alive = self.alive()
        return alive if self.reach is None else {int(j) for j in self.reach} & alive

    def _partners(self, view: CycleView) -> list[int]:
        return [int(j) for j in view.nb.slots[0, 1:][~view.fixed[0, 1:]]]

    def proposals(self, view, theta, y, iteration):
        self._slow()
        if self.asynchronous:
            return self._latest_proposals(view, theta, y, iteration)
        k, i = self.cycle, self.robot
        partners = self._partners(view)
        slot_of = {int(j): s for s, j in enumerate(view.nb.slots[0]) if s > 0}
        for j in partners:  # theta_ij, y_ij: i -> j
            s = slot_of[j]
            self._send(self.keys.prop(k, iteration, i, j), Proposal(theta[0, s], y[0, s]))
        if iteration == 0 and self._one_sided and not self.asynchronous:  # the others in range should not wait for i
            for j in sorted(self._reach_alive() - set(partners) - {i}):
                put(self.session, self.keys.prop(k, 0, i, j), NotPartner())
        incoming_theta, incoming_y = np.zeros_like(theta), np.zeros_like(y)
        arrived = np.zeros(view.nb.slots.shape, dtype=bool)
        incoming_theta[0, 0], incoming_y[0, 0], arrived[0, 0] = theta[0, 0], y[0, 0], True  # its own, to itself
        for j, message in self._round("prop", iteration, partners).items():
            s = slot_of[j]
            incoming_theta[0, s], incoming_y[0, s], arrived[0, s] = message.theta, message.y, True
        self._mark = time.perf_counter()
        return incoming_theta, incoming_y, arrived

    # -- asynchronous ADMM -------------------------------------------------------------------------
    def _newest(self, view, iteration: int) -> dict:
        """{slot: Iterate} of each partner's newest message this cycle, at most ``staleness`` of
        its iterations older than this one (older is not used: it counts as missing)."""
        out = {}
        for s, j in enumerate(view.nb.slots[0]):
            if s == 0 or j < 0 or view.fixed is not None and view.fixed[0, s]:
                continue
            got = self.inbox.newest(self.cycle, int(j))
            if got is None:
                continue
            age = iteration - got[0]
            if age > self.staleness:
                continue
            message = decode(got[1])
            if isinstance(message, Iterate):
                self.heard[int(j)] = True
                self.stats.oldest_used = max(self.stats.oldest_used, max(age, 0))
                out[s] = message
        return out

    def _latest_proposals(self, view, theta, y, iteration):
        self._outgoing = (theta, y)
        incoming_theta, incoming_y = np.zeros_like(theta), np.zeros_like(y)
        arrived = np.zeros(view.nb.slots.shape, dtype=bool)
        incoming_theta[0, 0], incoming_y[0, 0], arrived[0, 0] = theta[0, 0], y[0, 0], True
        for s, message in self._newest(view, iteration).items():
            incoming_theta[0, s], incoming_y[0, s], arrived[0, s] = message.theta, message.y, True
        self._mark = time.perf_counter()
        return incoming_theta, incoming_y, arrived

    def _latest_consensus(self, view, z, iteration):
        k, i = self.cycle, self.robot
        theta, y = self._outgoing
        slot_of = {int(j): s for s, j in enumerate(view.nb.slots[0]) if s > 0}
        for j in self._partners(view):  # one message per neighbour: theta_ij, y_ij and z_i
            s = slot_of[j]
            self._send(self.keys.iterate(k, iteration, i, j), Iterate(iteration, theta[0, s], y[0, s], z[0]))
        if self.pace > 0:  # at real time the iterations keep the clock, waiting for no one: iteration n ends
            # where the synchronous schedule closes its z round (a late agent goes on at once)
            left = self._cycle_start + self.closes[min(2 + 2 * iteration, len(self.closes) - 1)] - time.monotonic()
            if left > 0:
                time.sleep(left)
        received = np.zeros(view.nb.slots.shape + (2,))
        came = np.zeros(view.nb.slots.shape, dtype=bool)
        received[0, 0] = z[0]
        for s, message in self._newest(view, iteration).items():
            received[0, s], came[0, s] = message.z, True
        self._mark = time.perf_counter()
        return received, came

    def consensus(self, view, z, iteration):
        self._slow()
        if self.asynchronous:
            return self._latest_consensus(view, z, iteration)
        k, i = self.cycle, self.robot
        partners = self._partners(view)
        slot_of = {int(j): s for s, j in enumerate(view.nb.slots[0]) if s > 0}
        for j in partners:  # z_i: i -> j
            self._send(self.keys.z(k, iteration, i, j), Consensus(z[0]))
        received = np.zeros(view.nb.slots.shape + (2,))
        came = np.zeros(view.nb.slots.shape, dtype=bool)
        received[0, 0] = z[0]
        for j, message in self._round("z", iteration, partners).items():
            received[0, slot_of[j]], came[0, slot_of[j]] = message.z, True
        self._mark = time.perf_counter()
        return received, came

    def end(self) -> None:
        if self.asynchronous:  # what came during the iterations: this cycle's states, signs of life
            k = self.cycle
            for j in (self.reach if self.reach is not None else []):
                j = int(j)
                payload = self.inbox.take(("bcast", k, None, j))
                if payload is not None:
                    message = decode(payload)
                    if isinstance(message, Broadcast):
                        self.held_state[j], self.held_theta[j] = message.state, message.theta
                        self.held_cycle[j], self.known[j] = k, True
                self.heard[j] |= self.inbox.heard_from.get(j, -np.inf) >= self._previous_end  # any message since
            self._previous_end = time.monotonic()
        self.silence = np.where(self.linked, np.where(self.heard, 0, self.silence + 1), 0)
