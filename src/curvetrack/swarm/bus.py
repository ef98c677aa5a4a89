"""The Zenoh side of the swarm: sessions that stay on this host unless told otherwise, the key
expressions of every message, a typed put, and an inbox that rounds wait on. What each payload
holds is :mod:`curvetrack.swarm.messages`'.

Key expressions (``<run>`` names the run; k the cycle, n the ADMM iteration, i and j robots;
"from/to" order as written):

| key | from → to | message |
|---|---|---|
| ``ct/<run>/k/<k>/state/<i>`` | world → agent i | State |
| ``ct/<run>/k/<k>/bcast/<i>/<j>`` | agent i → agent j | Broadcast (or Lost) |
| ``ct/<run>/k/<k>/it/<n>/prop/<i>/<j>`` | agent i → agent j | Proposal (or Lost, NotPartner) |
| ``ct/<run>/k/<k>/it/<n>/z/<j>/<i>`` | agent j → agent i | Consensus (or Lost) |
| ``ct/<run>/k/<k>/it/<n>/iter/<i>/<j>`` | agent i → agent j | Iterate (asynchronous ADMM) |
| ``ct/<run>/k/<k>/theta/<i>`` | agent i → world | Theta |
| ``ct/<run>/k/<k>/sense/<s>/<i>`` | world → agent i | Sense: sub-step s, with the safety filter on |
| ``ct/<run>/k/<k>/cmd/<s>/<i>`` | agent i → world | Command: sub-step s |
| ``ct/<run>/report/<i>`` | agent i → world | JSON: its message counts and round latencies, at the end |
| ``ct/<run>/ctl/stop`` | world → all | empty: the run is over |
| ``ct/<run>/hello/<i>/<j>`` | agent i → agent j | Hello |
| ``ct/<run>/join/<i>``, ``ct/<run>/welcome/<i>`` | agent i → world, world → agent i | Join, Welcome |
| ``ct/<run>/alive/world``, ``ct/<run>/alive/agent/<i>`` | liveliness tokens: the process is running | |
| ``ct/<run>/alive/ready/<i>`` | liveliness token: agent i hears every other agent | |
| ``ct/<run>/alive/dead/<i>`` | liveliness token of the world: agent i died before the start; nobody waits for it | |
"""

from __future__ import annotations

import re
import socket
import threading
import time
from typing import Callable, Iterable, Optional

from curvetrack.swarm import SwarmError
from curvetrack.swarm.messages import Lost, NotPartner, encode

__all__ = ["BLOCK", "Liveliness", "claimed", "EndpointError", "check_endpoint", "free_port", "open_session", "Keys",
           "Inbox", "put"]

try:  # every message of a round matters: block rather than drop when a queue is full (Zenoh's default drops)
    from zenoh import CongestionControl as _CongestionControl

    BLOCK = _CongestionControl.BLOCK
except ImportError:  # pragma: no cover - zenoh is a dependency; the CLI reports its absence
    BLOCK = None
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws)/(?P<host>\[[0-9a-fA-F:]+\]|[A-Za-z0-9.\-]+):(?P<port>[0-9]{1,5})$")
_SOCKET = re.compile(r"^unixsock-stream/\S+$")
_MARKERS = (bytes([Lost.CODE]), bytes([NotPartner.CODE]))  # messages without data: not a sign of life


class EndpointError(SwarmError, ValueError):
    """An endpoint that is not Zenoh's ``PROTO/HOST:PORT`` (or ``unixsock-stream/PATH``)."""


def check_endpoint(text: str, key: str = "--listen") -> str:
    """``text`` if it is a Zenoh endpoint (``tcp/127.0.0.1:7447``, ``udp/...``, ``tls/...``,
    ``quic/...``, ``ws/...``, ``unixsock-stream/PATH``), else :class:`EndpointError`."""
    match = _ENDPOINT.match(text or "")
    if match is None and not _SOCKET.match(text or ""):
        raise EndpointError(f"{key}: {text!r} is not an endpoint like tcp/127.0.0.1:7447")
    if match is not None and not 0 <= int(match.group("port")) <= 65535:
        raise EndpointError(f"{key}: port {match.group('port')} is out of range (0-65535)")
    return text


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now (the OS's choice)."""
    with socket.socket() as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def open_session(listen: Iterable[str] = (), connect: Iterable[str] = ()):
    """A Zenoh peer session listening and connecting where told, multicast scouting off (so
    nothing is announced beyond the endpoints given; peers still learn of each other through
    the ones they connect to)."""
    import json

    import zenoh

    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(config)


class Keys:
    """The key expressions of one run (module docstring)."""

    def __init__(self, run: str):
        if not re.fullmatch(r"[A-Za-z0-9_\-]+", run):
            raise EndpointError(f"--run: {run!r} must be letters, digits, '-' or '_'")
        self.root = f"ct/{run}"

    def state(self, k, i): return f"{self.root}/k/{k}/state/{i}"  # noqa: E704
    def bcast(self, k, i, j): return f"{self.root}/k/{k}/bcast/{i}/{j}"  # noqa: E704
    def prop(self, k, n, i, j): return f"{self.root}/k/{k}/it/{n}/prop/{i}/{j}"  # noqa: E704
    def z(self, k, n, j, i): return f"{self.root}/k/{k}/it/{n}/z/{j}/{i}"  # noqa: E704
    def iterate(self, k, n, i, j): return f"{self.root}/k/{k}/it/{n}/iter/{i}/{j}"  # noqa: E704
    def theta(self, k, i): return f"{self.root}/k/{k}/theta/{i}"  # noqa: E704
    def sense(self, k, s, i): return f"{self.root}/k/{k}/sense/{s}/{i}"  # noqa: E704
    def command(self, k, s, i): return f"{self.root}/k/{k}/cmd/{s}/{i}"  # noqa: E704
    def report(self, i): return f"{self.root}/report/{i}"  # noqa: E704
    def stop(self): return f"{self.root}/ctl/stop"  # noqa: E704
    def alive_world(self): return f"{self.root}/alive/world"  # noqa: E704
    def alive_agent(self, i): return f"{self.root}/alive/agent/{i}"  # noqa: E704
    def ready(self, i): return f"{self.root}/alive/ready/{i}"  # noqa: E704
    def given_up(self, i): return f"{self.root}/alive/dead/{i}"  # noqa: E704
    def hello(self, i, j): return f"{self.root}/hello/{i}/{j}"  # noqa: E704
    def join(self, i): return f"{self.root}/join/{i}"  # noqa: E704
    def welcome(self, i): return f"{self.root}/welcome/{i}"  # noqa: E704

    def to_agent(self, i) -> list[str]:
        """What agent i subscribes to: its state, and the messages addressed to it."""
        r = self.root
        return [f"{r}/k/*/state/{i}", f"{r}/k/*/bcast/*/{i}", f"{r}/k/*/it/*/prop/*/{i}", f"{r}/k/*/it/*/z/*/{i}",
                f"{r}/k/*/it/*/iter/*/{i}",
                f"{r}/ctl/**", f"{r}/hello/*/{i}", f"{r}/welcome/{i}"]

    def parse(self, key: str) -> Optional[tuple]:
        """(kind, k, n, sender) of a key under this run, or None."""
        parts = key[len(self.root) + 1:].split("/") if key.startswith(self.root + "/") else []
        try:
            if parts[:1] == ["k"]:
                k = int(parts[1])
                if parts[2] == "it":
                    return parts[4], k, int(parts[3]), int(parts[5])
                if parts[2] in ("sense", "cmd"):  # (kind, k, sub-step, robot)
                    return parts[2], k, int(parts[3]), int(parts[4])
                return parts[2], k, None, int(parts[3])
            if parts[:1] == ["report"]:
                return "report", None, None, int(parts[1])
            if parts[:2] == ["ctl", "stop"]:
                return "stop", None, None, None
            if parts[:1] == ["hello"]:
                return "hello", None, None, int(parts[1])
            if parts[:1] in (["join"], ["welcome"]):
                return parts[0], None, None, int(parts[1])
        except (IndexError, ValueError):
            return None
        return None


def put(session, key: str, message) -> int:
    """Send ``message`` (:mod:`~curvetrack.swarm.messages`) at once, blocking rather than dropping
    when a queue is full (every message of a round matters); its size in bytes."""
    payload = encode(message)
    session.put(key, payload, express=True, congestion_control=BLOCK)
    return len(payload)


class Inbox:
    """Messages received by one process, by (kind, k, n, sender), for rounds to wait on."""

    def __init__(self, keys: Keys):
        self.keys = keys
        self._items: dict = {}
        self._changed = threading.Condition()
        self.stopped = False
        self.hellos: dict[int, bytes] = {}  # sender -> its hello (its version in the header)
        self.arrived: dict = {}  # (kind, k, n, sender) -> time.monotonic() of arrival, for state messages
        self._waiting: set = set()  # what the waiting round still lacks: it is woken when that is empty
        self.latest: dict = {}  # (k, sender) -> (n, payload): the newest Iterate of each sender (asynchronous ADMM)
        self.heard_from: dict[int, float] = {}  # sender -> when its last message with data came (time.monotonic())

    def handler(self, sample) -> None:
        """A Zenoh subscriber callback (runs on Zenoh's threads)."""
        parsed = self.keys.parse(str(sample.key_expr))
        if parsed is None:
            return
        payload = bytes(sample.payload.to_bytes()) if hasattr(sample.payload, "to_bytes") else bytes(sample.payload)
        with self._changed:
            if parsed[0] in ("bcast", "prop", "z", "iter") and payload[1:2] not in _MARKERS:
                self.heard_from[parsed[3]] = time.monotonic()  # a sign of life: a message with data
            if parsed[0] == "stop":
                self.stopped = True
            elif parsed[0] == "hello":
                self.hellos[parsed[3]] = payload
            elif parsed[0] == "iter":  # asynchronous ADMM: only the latest of each sender matters
                _, k, n, sender = parsed
                held = self.latest.get((k, sender))
                if held is None or n > held[0]:
                    self.latest[(k, sender)] = (n, payload)
                return
            else:
                self._items[parsed] = payload
                if parsed[0] == "state":
                    self.arrived[parsed] = time.monotonic()
                if parsed not in self._waiting:
                    return  # not what the round waits for: no need to wake it
                self._waiting.discard(parsed)
                if self._waiting:
                    return  # the round would only find that more is missing (a wake-up costs the GIL)
            self._changed.notify_all()

    def wait(self, wanted: Iterable[tuple], deadline: float, also=lambda: False) -> dict:
        """The wanted messages that arrive by ``deadline`` (time.monotonic), removed from the
        inbox; returns early once all are in, the run is stopped, or ``also()`` holds."""
        wanted = set(wanted)
        with self._changed:
            self._waiting = wanted - self._items.keys()
            while True:
                if not self._waiting or self.stopped or also():
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._changed.wait(min(left, 0.05))
            self._waiting = set()
            return {key: self._items.pop(key) for key in wanted if key in self._items}

    def peek(self, key: tuple) -> bool:
        return key in self._items

    def take(self, key: tuple) -> Optional[bytes]:
        with self._changed:
            return self._items.pop(key, None)

    def arrival(self, key: tuple) -> float:
        """When the state message ``key`` came (time.monotonic(); now if unknown); forgets the
        arrivals of that cycle and the ones before."""
        with self._changed:
            came = self.arrived.pop(key, time.monotonic())
            for old in [old for old in self.arrived if old[1] <= key[1]]:
                del self.arrived[old]
            return came

    def newest(self, k: int, sender: int) -> Optional[tuple[int, bytes]]:
        """Asynchronous ADMM: the newest Iterate of ``sender`` in cycle k, (its iteration, payload)."""
        with self._changed:
            return self.latest.get((k, sender))

    def late(self, before_cycle: int) -> int:
        """Drop what is left of cycles before ``before_cycle``; how many were messages that came
        after their round had closed (not the markers of one-sided sets)."""
        with self._changed:
            for old in [key for key in self.latest if key[0] < before_cycle]:
                del self.latest[old]
            old = [key for key in self._items if key[1] is not None and key[1] < before_cycle]
            late = sum(1 for key in old if self._items[key][1:2] != bytes([NotPartner.CODE]))
            for key in old:
                del self._items[key]
            return late

    def notify(self) -> None:
        with self._changed:
            self._changed.notify_all()


class Liveliness:
    """The set of live tokens under a key prefix, kept current by a liveliness subscriber."""

    def __init__(self, session, prefix: str, on_change: Callable[[], None] = lambda: None):
        import zenoh

        self._kind_put = zenoh.SampleKind.PUT
        self._lock = threading.Lock()
        self.alive: set[int] = set()
        self.seen: set[int] = set()
        self.died: dict[int, float] = {}  # id -> when its token's loss was noticed (time.time(), Unix seconds)
        self._on_change = on_change
        self._prefix = prefix
        self._subscriber = session.liveliness().declare_subscriber(f"{prefix}/*", self._handle, history=True)

    def _handle(self, sample) -> None:
        try:
            member = int(str(sample.key_expr).rsplit("/", 1)[1])
        except ValueError:
            return
        with self._lock:
            if sample.kind == self._kind_put:
                self.alive.add(member)
                self.seen.add(member)
            else:
                self.alive.discard(member)
                self.died.setdefault(member, time.time())
        self._on_change()

    def __call__(self) -> set[int]:
        with self._lock:
            return set(self.alive)


def claimed(session, key: str, timeout: float = 0.5) -> bool:
    """Does a live token ``key`` exist?"""
    for reply in session.liveliness().get(key, timeout=timeout):
        if getattr(reply, "ok", None) is not None:
            return True
    return False
