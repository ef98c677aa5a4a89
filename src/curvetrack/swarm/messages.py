"""The swarm's messages, typed: one dataclass and one codec per kind.

Every payload is ``[version (1 byte)][kind (1 byte)][body]``, the body little-endian float64
values in the order each class lists its fields (counts as floats, a trailing array's length
before it where there is one). :func:`encode` and :func:`decode` are the only code that reads or
writes a payload; :func:`decode` refuses, in one line (:class:`MessageError`), a payload of
another :data:`VERSION` — a world and an agent of different curvetrack versions refuse each
other at their first exchange (:class:`Join`, :class:`Welcome`) — and one that is malformed.

| kind | from → to | body |
|---|---|---|
| :class:`State` | world → agent i | d, i's measured state (d), s since the world's cycle began; R, the robots in i's radio range (R); S, S × (robot, stopped 0/1), S × state (d): what i's sensors see |
| :class:`Broadcast` | agent i → agent j | x_ii (d), theta_ii (2) (Algorithm 4.1, line 8) |
| :class:`Proposal` | agent i → agent j | theta_ij (2), y_ij (2) (lines 10-11) |
| :class:`Consensus` | agent j → agent i | z_j (2) (line 12) |
| :class:`Iterate` | agent i → agent j | asynchronous ADMM: i's iteration count, theta_ij (2), y_ij (2), z_i (2) |
| :class:`Lost` | agent i → agent j | none: a message its injected loss dropped (sent at ``--pace 0`` only, so that nobody waits for it) |
| :class:`NotPartner` | agent i → agent j | none: "I do not count you as a partner this cycle" (one-sided neighbour sets) |
| :class:`Theta` | agent i → world | theta_i (2), neighbours, fell back (0/1), messages sent and lost this cycle, the cycle's wall time [s], S, S solve times [s], S successes (0/1) |
| :class:`Sense` | world → agent i | each sub-step, with the safety filter on: t, the sub-step [s], the law's command (2), n, the robots its range sensors see, i first (n), their positions (n × 2) and velocities (n × 2) |
| :class:`Command` | agent i → world | its filtered command (2), the filter's status and neighbour count |
| :class:`Hello` | agent i → agent j | none: repeated until the run starts, so that every pair's link is up |
| :class:`Join` | agent i → world | i: the agent's first word to the world, repeated until welcomed |
| :class:`Welcome` | world → agent i | i: the world's answer (its version in the header) |
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, fields
from typing import ClassVar

import numpy as np

__all__ = ["VERSION", "MessageError", "State", "Broadcast", "Proposal", "Consensus", "Iterate", "Lost", "NotPartner",
           "Theta", "Sense", "Command",
           "Hello", "Join", "Welcome", "encode", "decode"]

VERSION = 3  # 2: State carries the radio range and what the sensors see; Iterate (asynchronous ADMM); 3: Sense, Command


class MessageError(ValueError):
    """A payload that is not a message of this version; ``str(error)`` is one line."""


_EMPTY = np.zeros(0)


def _floats(array) -> np.ndarray:
    return np.ascontiguousarray(array, dtype="<f8").ravel()


@functools.cache
def _names(cls) -> tuple:
    """A message class's field names, read once (not per message)."""
    return tuple(f.name for f in fields(cls))


@functools.cache
def _types(cls) -> tuple:
    return tuple(f.type for f in fields(cls))


@dataclass(frozen=True)
class _Message:
    CODE: ClassVar[int]
    SIZES: ClassVar[tuple] = ()  # each field's count of values, in order (None: the rest)

    def body(self) -> np.ndarray:
        """The float64 values after the header."""
        names = _names(type(self))
        if not names:
            return _EMPTY
        if len(names) == 1:
            return _floats(getattr(self, names[0]))
        return np.concatenate([_floats(getattr(self, name)) for name in names])

    @classmethod
    def from_body(cls, values: np.ndarray) -> "_Message":
        fixed = sum(n for n in cls.SIZES if n is not None)
        if len(values) < fixed or (None not in cls.SIZES and len(values) != fixed):
            raise MessageError(f"a malformed {cls.__name__} message ({len(values)} values)")
        parts, at = [], 0
        for kind, size in zip(_types(cls), cls.SIZES):
            size = len(values) - fixed if size is None else size
            part = values[at:at + size]
            parts.append(int(part[0]) if kind == "int" else float(part[0]) if kind == "float" else part.copy())
            at += size
        return cls(*parts)


@dataclass(frozen=True)
class State(_Message):
    """Robot i's measured ``state``, the seconds ``since_cycle_start``, the robots in its radio
    range ``reach`` (the links of the cycle: who can hear whom, the world's truth), and what its
    sensors see: ``sensed`` robots, whether each is ``stopped`` (its agent is gone), and their
    measured ``sensed_states`` (S, d)."""

    CODE: ClassVar[int] = 1
    state: np.ndarray
    since_cycle_start: float
    reach: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    sensed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    stopped: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    sensed_states: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    def __post_init__(self):  # (S, d) even when nothing is sensed
        object.__setattr__(self, "sensed_states", np.asarray(self.sensed_states, dtype=float).reshape(
            len(np.asarray(self.sensed)), len(np.asarray(self.state))))

    def body(self):
        d, reach, sensed = len(self.state), np.asarray(self.reach), np.asarray(self.sensed)
        return np.concatenate([_floats([d]), _floats(self.state), _floats([self.since_cycle_start, len(reach)]),
                               _floats(reach), _floats([len(sensed)]), _floats(sensed), _floats(self.stopped),
                               _floats(np.asarray(self.sensed_states).reshape(len(sensed), d) if len(sensed) else [])])

    @classmethod
    def from_body(cls, values):
        try:
            d = int(values[0])
            at = 1 + d
            state, since, r = values[1:at].copy(), float(values[at]), int(values[at + 1])
            reach = values[at + 2: at + 2 + r].astype(int)
            at += 2 + r
            s = int(values[at])
            sensed = values[at + 1: at + 1 + s].astype(int)
            stopped = values[at + 1 + s: at + 1 + 2 * s] > 0.5
            rows = values[at + 1 + 2 * s:]
            if d < 1 or r < 0 or s < 0 or len(state) != d or len(reach) != r or len(rows) != s * d:
                raise ValueError
        except (IndexError, ValueError, OverflowError):
            raise MessageError(f"a malformed {cls.__name__} message ({len(values)} values)") from None
        return cls(state, since, reach, sensed, stopped, rows.reshape(s, d).copy())


@dataclass(frozen=True)
class Broadcast(_Message):
    CODE: ClassVar[int] = 2
    SIZES: ClassVar[tuple] = (None, 2)
    state: np.ndarray
    theta: np.ndarray


@dataclass(frozen=True)
class Proposal(_Message):
    CODE: ClassVar[int] = 3
    SIZES: ClassVar[tuple] = (2, 2)
    theta: np.ndarray
    y: np.ndarray


@dataclass(frozen=True)
class Consensus(_Message):
    CODE: ClassVar[int] = 4
    SIZES: ClassVar[tuple] = (2,)
    z: np.ndarray


@dataclass(frozen=True)
class Iterate(_Message):
    """Asynchronous ADMM: i's ``count``-th iteration of this cycle, theta_ij and y_ij (its
    proposal for j) and z_i (its consensus value), in one message per neighbour."""

    CODE: ClassVar[int] = 11
    SIZES: ClassVar[tuple] = (1, 2, 2, 2)
    count: int
    theta: np.ndarray
    y: np.ndarray
    z: np.ndarray


@dataclass(frozen=True)
class Lost(_Message):
    CODE: ClassVar[int] = 5


@dataclass(frozen=True)
class NotPartner(_Message):
    CODE: ClassVar[int] = 6


@dataclass(frozen=True)
class Theta(_Message):
    CODE: ClassVar[int] = 7
    theta: np.ndarray
    neighbours: int
    fell_back: int
    sent: int
    lost: int
    cycle_time_s: float
    solve_times_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    solve_success: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def body(self):
        head = [*self.theta, self.neighbours, self.fell_back, self.sent, self.lost, self.cycle_time_s,
                len(self.solve_times_s)]
        return np.concatenate([_floats(head), _floats(self.solve_times_s), _floats(self.solve_success)])

    @classmethod
    def from_body(cls, values):
        if len(values) < 8 or len(values) != 8 + 2 * int(values[7]):
            raise MessageError(f"a malformed {cls.__name__} message ({len(values)} values)")
        solves = int(values[7])
        return cls(values[:2].copy(), int(values[2]), int(values[3]), int(values[4]), int(values[5]), float(values[6]),
                   values[8:8 + solves].copy(), values[8 + solves:] > 0.5)


@dataclass(frozen=True)
class Sense(_Message):
    """What robot i's range sensors and its own state give its safety filter at a sub-step: the
    time ``t`` [s], the ``step`` [s] the command is held, the law's command ``wanted`` (2), the
    ``robots`` seen (i first, then the others in order of index), their ``points`` (n, 2) and
    ``velocities`` (n, 2)."""

    CODE: ClassVar[int] = 12
    t: float
    step: float
    wanted: np.ndarray
    robots: np.ndarray
    points: np.ndarray
    velocities: np.ndarray

    def body(self):
        n = len(self.robots)
        return np.concatenate([_floats([self.t, self.step]), _floats(self.wanted), _floats([n]), _floats(self.robots),
                               _floats(self.points), _floats(self.velocities)])

    @classmethod
    def from_body(cls, values):
        try:
            n = int(values[4])
            if n < 1 or len(values) != 5 + 5 * n:
                raise ValueError
        except (IndexError, ValueError, OverflowError):
            raise MessageError(f"a malformed {cls.__name__} message ({len(values)} values)") from None
        at = 5 + n
        return cls(float(values[0]), float(values[1]), values[2:4].copy(), values[5:at].astype(int),
                   values[at:at + 2 * n].reshape(n, 2).copy(), values[at + 2 * n:].reshape(n, 2).copy())


@dataclass(frozen=True)
class Command(_Message):
    """Robot i's filtered ``command`` (2) for a sub-step, the filter's ``status`` (0 unchanged,
    1 changed, 2 infeasible, 3 a non-finite input: :class:`~curvetrack.safety.FilterResult`) and
    its neighbour ``count``."""

    CODE: ClassVar[int] = 13
    SIZES: ClassVar[tuple] = (2, 1, 1)
    command: np.ndarray
    status: int
    count: int


@dataclass(frozen=True)
class Hello(_Message):
    CODE: ClassVar[int] = 8


@dataclass(frozen=True)
class Join(_Message):
    CODE: ClassVar[int] = 9
    SIZES: ClassVar[tuple] = (1,)
    robot: int


@dataclass(frozen=True)
class Welcome(Join):
    CODE: ClassVar[int] = 10


_KINDS = {kind.CODE: kind for kind in (State, Broadcast, Proposal, Consensus, Lost, NotPartner, Theta, Hello, Join,
                                       Welcome, Iterate, Sense, Command)}


def encode(message: _Message, version: int = VERSION) -> bytes:
    """The payload of ``message`` (``version``: this one's; another only to test a refusal)."""
    return bytes([version, message.CODE]) + message.body().tobytes()


def decode(payload: bytes) -> _Message:
    """The message of a payload; :class:`MessageError` for another version or a malformed one."""
    if len(payload) < 2 or (len(payload) - 2) % 8:
        raise MessageError(f"a malformed message ({len(payload)} bytes)")
    if payload[0] != VERSION:
        raise MessageError(f"a message of version {payload[0]} came, this curvetrack speaks version {VERSION}: run the "
                           "world and every agent from the same curvetrack")
    kind = _KINDS.get(payload[1])
    if kind is None:
        raise MessageError(f"a message of unknown kind {payload[1]}")
    return kind.from_body(np.frombuffer(payload, dtype="<f8", offset=2))
