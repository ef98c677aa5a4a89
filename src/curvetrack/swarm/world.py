"""The world of a swarm run: the true plant of every robot (:class:`~curvetrack.sim.dmpc.DmpcWorld`,
the code the in-process simulator runs), its measured states sent to the agents each cycle,
their thetas received and applied, and the record — the same trace as ``curvetrack run`` plus
``network.json``.

At ``pace`` > 0 a cycle lasts ``mpc.dt / pace`` of wall time: a theta not in by then is a
missed cycle (the robot keeps its last theta). At ``pace`` = 0 the world waits for every live
agent. An agent whose liveliness token goes (its process died) is stopped where it is from
that cycle on, and the time is recorded. An agent of another message version is refused when
it joins (:class:`~curvetrack.swarm.messages.Join`).

With the safety filter on, each robot's agent filters its own command (``filter_in = "agents"``,
the default): at every sub-step the world sends agent i what its range sensors see
(:class:`~curvetrack.swarm.messages.Sense`: the robots within ``safety.sensing_range`` of it, their
measured positions and velocities, and its law's command) and waits for its
:class:`~curvetrack.swarm.messages.Command`; a command not in by the sub-step's end (real time) or
from an agent that died is replaced by braking and counted (``filter_missed``). ``filter_in =
"world"`` filters every robot in the world instead, as ``curvetrack run`` does.
"""

from __future__ import annotations

import json
import secrets
import time
from typing import Callable

import numpy as np

from curvetrack.dmpc.strategy import CycleSolves, SolveLog
from curvetrack.experiments.metrics import percentiles_ms
from curvetrack.swarm import SwarmError, check_swarm
from curvetrack.swarm.bus import EndpointError, Inbox, Keys, Liveliness, check_endpoint, claimed, open_session, put
from curvetrack.swarm.messages import MessageError, Sense, State, Welcome, decode

__all__ = ["WorldError", "World", "run_name"]

WAITING_NOTE_S = 5.0  # how often the world says whom it still waits for


class WorldError(SwarmError):
    """A one-line refusal or failure of the world (exit 2)."""


def run_name(stem: str, unique: bool = True) -> str:
    """A run name (key expressions) from a scenario's name: letters, digits, '-', '_'."""
    base = "".join(c if c.isalnum() or c in "-_" else "-" for c in stem)[:40] or "run"
    return f"{base}-{secrets.token_hex(3)}" if unique else base


class _Record:
    """What the world records of the agents' thetas, cycle by cycle."""

    def __init__(self, count: int):
        self.log = SolveLog()
        self.fallbacks = self.sent = 0
        self.latencies: list[float] = []
        self.lost_rows: list[np.ndarray] = []
        self.agent_cycle_s: list[float] = []
        self.count = count
        self.missed_per_robot = np.zeros(count, dtype=int)
        self.theta_cycle = np.full(count, -1)  # the cycle each robot's applied theta was computed in (-1: theta_d)
        self.theta_age_max = 0  # cycles: the oldest theta a live robot acted on

    def cycle(self, k: int, got: dict, theta: np.ndarray, wanted) -> np.ndarray:
        """Apply the thetas that came in cycle k (robots in order); their neighbour counts."""
        counts, lost = np.zeros(self.count, dtype=int), np.zeros(self.count, dtype=int)
        for robot, message in sorted(got.items()):
            theta[robot] = message.theta
            counts[robot], lost[robot] = message.neighbours, message.lost
            self.fallbacks += message.fell_back
            self.sent += message.sent
            self.agent_cycle_s.append(message.cycle_time_s)
            success = message.solve_success.tolist()
            self.log.add(k, CycleSolves((robot,) * len(success), tuple(range(len(success))),
                                        tuple(message.solve_times_s.tolist()), tuple(success),
                                        tuple("success" if ok else "failure" for ok in success)))
        wanted = sorted(wanted)
        for robot in wanted:
            if robot in got:
                self.theta_cycle[robot] = k
            else:
                self.missed_per_robot[robot] += 1
        if wanted:
            self.theta_age_max = max(self.theta_age_max, int(np.max(k - self.theta_cycle[wanted])))
        self.lost_rows.append(lost)
        return counts

    @property
    def missed(self) -> int:
        """Thetas that missed their period, all robots."""
        return int(self.missed_per_robot.sum())


class World:
    """The world of a validated distributed ``kind = "dmpc"`` scenario, listening at ``listen``
    under the run name ``run``; :meth:`simulate` is a simulator for
    :func:`~curvetrack.experiments.runner.execute`, :attr:`network` its report afterwards."""

    def __init__(self, settings, listen: str, run: str, pace: float = 0.0, wait: float = 60.0,
                 echo: Callable[[str], None] = lambda _: None, agent_timeout: float = 60.0, filter_in: str = "agents"):
        check_swarm(settings)
        if filter_in not in ("agents", "world"):
            raise WorldError(f"--filter-in: {filter_in!r} is not 'agents' or 'world'")
        self.filter_in = filter_in
        self.filter_missed = 0
        try:
            self.listen, self.keys = check_endpoint(listen, "--listen"), Keys(run)
        except EndpointError as error:
            raise WorldError(str(error)) from None
        self.run, self.pace, self.wait, self.echo, self.agent_timeout = run, pace, wait, echo, agent_timeout
        self.network: dict = {}

    def files(self) -> dict:
        """The files the world adds to the run's directory."""
        return {"network.json": self.network}

    def simulate(self, settings, config, progress=None, should_stop=None):
        """Run every cycle with the agents (until ``should_stop()``); returns the trace."""
        from curvetrack.starts import load_kd_tree

        load_kd_tree()  # each cycle pairs the robots with it (_reach): not in the first cycle
        try:
            session = open_session(listen=[self.listen])
        except Exception as error:  # zenoh.ZError: the endpoint cannot be bound
            raise WorldError(f"--listen: cannot listen on {self.listen}: {str(error).splitlines()[0]}") from None
        try:
            return self._simulate(session, config, progress, should_stop or (lambda: False))
        except MessageError as error:
            raise WorldError(f"world: {error}") from None
        finally:
            session.close()

    def _simulate(self, session, config, progress, should_stop):
        keys, count = self.keys, config.count
        if claimed(session, keys.alive_world(), timeout=0.3):
            raise WorldError(f"--run: a world of run {self.run!r} is already running")
        self.inbox = Inbox(keys)
        self.agents = Liveliness(session, f"{keys.root}/alive/agent", self.inbox.notify)
        self.ready = Liveliness(session, f"{keys.root}/alive/ready", self.inbox.notify)
        self.session = session
        self._held = [session.declare_subscriber(f"{keys.root}/k/*/theta/*", self.inbox.handler),
                      session.declare_subscriber(f"{keys.root}/k/*/cmd/*/*", self.inbox.handler),
                      session.declare_subscriber(f"{keys.root}/report/*", self.inbox.handler),
                      session.declare_subscriber(f"{keys.root}/join/*", self._on_join),
                      session.liveliness().declare_token(keys.alive_world())]
        self._refused: list[str] = []
        self.started_agents()
        self._wait_for_agents(count, should_stop)
        world, record, wall, interrupted = self._cycles(config, progress, should_stop)
        session.put(keys.stop(), b"")  # the run is over
        reports = self._reports()
        self.network = self._network_report(record, config, reports)
        return self._trace(world, record, wall, interrupted, _presumed_dead(reports, count))

    def started_agents(self) -> None:
        """Called once the world listens: a launcher starts its agents here (:mod:`~curvetrack.swarm.launch`)."""

    def _on_join(self, sample) -> None:
        """A Zenoh callback: welcome a joining agent, or note that it speaks another version."""
        payload = bytes(sample.payload.to_bytes()) if hasattr(sample.payload, "to_bytes") else bytes(sample.payload)
        try:
            robot = decode(payload).robot
        except MessageError as error:
            self._refused.append(f"an agent ({str(sample.key_expr).rsplit('/', 1)[-1]}): {error}")
            self.inbox.notify()
            return
        put(self.session, self.keys.welcome(robot), Welcome(robot))

    def exited(self) -> set[int]:
        """Robots whose agent process is known to have ended (a launcher sees its children;
        by hand only liveliness tells)."""
        return set()

    def _wait_for_agents(self, count: int, should_stop) -> None:
        """Until every agent is ready (each hears every other: :meth:`Agent.handshake`) or dead,
        saying every :data:`WAITING_NOTE_S` whom it still waits for. An agent that dies before
        the start (its liveliness token went, or its process ended) is given up at once: a token
        ``alive/dead/<i>`` tells the others not to wait for it, and its robot is held where it
        starts, as crashed. Refused (one line) past ``--wait``, or if every agent died."""
        began = noted = time.monotonic()
        self.given_up: dict[int, object] = {}
        while True:
            ready = self.ready()
            dead = (self.agents.seen - self.agents()) | self.exited()
            for robot in sorted(dead - ready - set(self.given_up)):
                self.given_up[robot] = self.session.liveliness().declare_token(self.keys.given_up(robot))
                self.echo(f"world: agent {robot} died before the start; its robot is held where it starts")
            if len(ready | set(self.given_up)) >= count:
                break
            if self._refused:
                raise WorldError(f"world: refused {self._refused[0]}")
            now = time.monotonic()
            if now - began > self.wait:
                died = f", {len(self.given_up)} died" if self.given_up else ""
                raise WorldError(f"--wait: only {len(ready)} of {count} agents were ready within {self.wait:g} s "
                                 f"({len(self.agents())} appeared{died})")
            if now - noted > WAITING_NOTE_S:
                absent = sorted(set(range(count)) - self.agents() - set(self.given_up))
                self.echo(f"world: {len(ready)} of {count} agents ready; waiting for "
                          + (f"agents {_listed(absent)} to appear" if absent else "the handshake to finish"))
                noted = now
            if should_stop():
                raise KeyboardInterrupt
            time.sleep(0.05)
        if not ready:
            raise WorldError(f"world: every agent died before the start ({count} of {count})")
        self._held += list(self.given_up.values())
        self.echo(f"world: {len(ready)} agents connected in {time.monotonic() - began:.1f} s"
                  + (f" ({len(self.given_up)} died before the start)" if self.given_up else ""))

    def _cycles(self, config, progress, should_stop):
        """Every cycle: states out, thetas in, the plant advanced: (world, record, wall time,
        interrupted)."""
        from curvetrack.sim.dmpc import DmpcWorld

        world, record = DmpcWorld(config), _Record(config.count)
        if config.safety is not None and self.filter_in == "agents":
            world.filter_call = lambda *args, **named: self._agents_filter(world, *args, **named)
        theta = np.tile(np.asarray(config.ocp.theta_d, dtype=float), (config.count, 1))
        self._stopped_at, self.crashes, self._clock = {}, [], time.monotonic()
        start, interrupted = time.perf_counter(), False
        try:
            for k in range(config.cycles):
                if not self._cycle(world, record, k, theta, config.ocp.dt, should_stop):
                    interrupted = True  # Ctrl-C: this cycle is dropped, the finished ones are saved
                    break
                if progress is not None:
                    progress(world.completed, config.cycles)
        except KeyboardInterrupt:
            interrupted = True
        return world, record, time.perf_counter() - start, interrupted

    def _cycle(self, world, record: _Record, k: int, theta: np.ndarray, dt: float, should_stop) -> bool:
        """Cycle k; False when a stop was asked for before its thetas were in."""
        pace = self.pace
        began = time.monotonic()
        # at real time cycle k starts k periods after the first (no drift from the sleeps), or
        # now if the world is behind, and the schedule goes on from there
        if pace > 0 and began - (self._clock + k * dt / pace) > 0.1 * dt / pace:
            self._clock = began - k * dt / pace
        scheduled = self._clock + k * dt / pace if pace > 0 else began
        alive = self._notice_deaths(world, k, dt)
        self._alive = alive
        measured = world.measure()
        reach = self._reach(world, measured)
        sensed_all = world.config.network is not None and world.config.network.positions == "sensed"
        sense_stopped = world.config.network is None or world.config.network.sense_stopped
        for robot in sorted(alive):  # with the time since the cycle began, for the agents' round schedule
            near = reach[robot]
            dead = np.array([j not in alive for j in near], dtype=bool)
            shown = np.ones_like(dead) if sensed_all else dead if sense_stopped else np.zeros_like(dead)
            seen = near[shown]
            put(self.session, self.keys.state(k, robot), State(measured[robot], time.monotonic() - scheduled, near,
                                                               seen, dead[shown], measured[seen]))
        deadline = scheduled + dt / pace if pace > 0 else began + self.agent_timeout
        wanted = {("theta", k, None, robot) for robot in alive}
        got = self._collect(wanted, deadline, should_stop)
        if should_stop():
            return False
        record.latencies.append(time.monotonic() - began)
        counts = record.cycle(k, {key[3]: decode(payload) for key, payload in got.items()}, theta, alive)
        world.advance(theta.copy(), counts)
        if pace > 0:
            time.sleep(max(0.0, self._clock + (k + 1) * dt / pace - time.monotonic()))
        return True

    def _collect(self, wanted: set, deadline: float, should_stop=lambda: False) -> dict:
        """The ``wanted`` messages (keys ending in their sender) by ``deadline``, waiting only for
        senders whose agent is alive: one that dies while the others' messages are on their way
        stops the wait for itself, not for them."""
        got: dict = {}
        while not should_stop():
            live = self.agents()
            pending = {key for key in wanted if key not in got and key[3] in live}
            if not pending or time.monotonic() >= deadline:
                break
            senders = {key[3] for key in pending}
            got.update(self.inbox.wait(pending, deadline, also=lambda: should_stop() or not senders <= self.agents()))
            if self.inbox.stopped:
                break
        return got

    def _agents_filter(self, world, points, wanted, velocities, step, t, substep):
        """A sub-step's commands, each filtered by its robot's agent (module docstring): the
        FilterResult of every robot, braking where a command did not come."""
        from scipy.spatial import cKDTree

        from curvetrack.safety.filter import FilterResult

        safety, k, n = world.config.safety, world.completed, world.count
        velocities = np.zeros_like(points) if velocities is None else velocities
        out = safety.brake(velocities, step)
        status, counts = np.full(n, 2, dtype=np.int32), np.zeros(n, dtype=np.int32)
        finite = np.all(np.isfinite(points), axis=1)
        index = np.nonzero(finite)[0]
        tree = cKDTree(points[index]) if len(index) else None
        asked = sorted(set(self._alive) - set(np.nonzero(world.stopped())[0]))
        for robot in asked:  # what its range sensors see: the robots within the filter's range (a margin more)
            seen = (index[tree.query_ball_point(points[robot], safety.comm_range * (1 + 1e-6) + 1e-9)]
                    if finite[robot] and tree is not None else np.zeros(0, dtype=int))
            robots = np.concatenate([[robot], np.sort(seen[seen != robot])]).astype(int)
            put(self.session, self.keys.sense(k, substep, robot),
                Sense(float(t), float(step), wanted[robot], robots, points[robots], velocities[robots]))
        deadline = time.monotonic() + (step / self.pace if self.pace > 0 else self.agent_timeout)
        got = self._collect({("cmd", k, substep, robot) for robot in asked}, deadline)
        for (_, _, _, robot), payload in got.items():
            command = decode(payload)
            out[robot], status[robot], counts[robot] = command.command, command.status, command.count
        self.filter_missed += len(asked) - len(got)
        return FilterResult(out, status, counts)

    def _reach(self, world, measured: np.ndarray) -> list[np.ndarray]:
        """Each robot's radio range this cycle: the robots within ``robots.range`` of it (measured
        positions, the ``max_neighbours`` limit), as the in-process network's links are."""
        from curvetrack.admm.agent import limited_neighbourhood
        from curvetrack.dmpc.strategy import default_max_neighbours

        config = world.config
        cap = config.max_neighbours if config.max_neighbours is not None else default_max_neighbours(world.count)
        nb, _ = limited_neighbourhood(measured[:, :2], config.comm_range, cap)
        return [nb.slots[i, 1: 1 + nb.counts[i]].astype(int) for i in range(world.count)]

    def _notice_deaths(self, world, k: int, dt: float) -> set[int]:
        """The live agents; a robot whose agent is gone stops where it is from cycle k."""
        alive = self.agents()
        for robot in range(world.count):
            if robot not in alive and robot not in self._stopped_at:
                self._stopped_at[robot] = world.stopped_from[robot] = k * dt
                self.crashes.append({"robot": robot, "stopped_at_t": k * dt, "noticed_unix_s": self.agents.died.get(robot)})
                self.echo(f"world: agent {robot} is gone; its robot stops at t = {k * dt:g} s")
        return alive

    def _reports(self) -> dict[int, dict]:
        wanted = {("report", None, None, robot) for robot in self.agents()}
        got = self.inbox.wait(wanted, time.monotonic() + 3.0)
        return {robot: json.loads(payload.decode()) for (_, _, _, robot), payload in got.items()}

    def _trace(self, world, record: _Record, wall: float, interrupted: bool, presumed_dead: np.ndarray):
        done, count = world.completed, world.count
        return world.trace(wall, interrupted, **record.log.record(), fallbacks=record.fallbacks,
                           cycle_time_s=np.asarray(record.latencies[:done], dtype=float), messages_sent=record.sent,
                           messages_lost=np.array(record.lost_rows[:done], dtype=int).reshape(done, count),
                           presumed_dead=presumed_dead)

    def _network_report(self, record: _Record, config, reports: dict[int, dict]) -> dict:
        done, count = len(record.lost_rows), config.count
        spread = lambda values: {k: v for k, v in percentiles_ms(values).items() if k != "mean"}  # noqa: E731
        return {
            "run": self.run, "listen": self.listen, "pace": self.pace, "cycles": done, "robots": count,
            "cycle_latency_ms": spread(record.latencies[:done]), "agent_cycle_ms": spread(record.agent_cycle_s),
            "missed_thetas": int(record.missed), "missed_per_robot": record.missed_per_robot.tolist(),
            "theta_age_max": int(record.theta_age_max), "synchrony": config.admm.synchrony,
            "staleness": config.admm.staleness,
            "oldest_value_used_iterations": max((r.get("oldest_value_used_iterations", 0) for r in reports.values()),
                                                default=0),
            "messages_per_cycle": sum(r["sent"] for r in reports.values()) / done if done else None,
            "bytes_per_cycle": sum(r["bytes_sent"] for r in reports.values()) / done if done else None,
            "crashes": self.crashes, "filter_in": self.filter_in if config.safety is not None else None,
            "filter_missed": int(self.filter_missed),
            "agents": {str(robot): reports.get(robot, {"crashed": True}) for robot in range(count)},
        }


def _presumed_dead(reports: dict[int, dict], count: int) -> np.ndarray:
    """Per robot, when an agent first presumed it dead [s] (nan: none did)."""
    presumed = np.full(count, np.nan)
    for report in reports.values():
        for robot, t in report.get("presumed_dead", {}).items():
            presumed[int(robot)] = t if np.isnan(presumed[int(robot)]) else min(presumed[int(robot)], t)
    return presumed


def _listed(robots: list[int]) -> str:
    return ", ".join(map(str, robots[:12])) + (", ..." if len(robots) > 12 else "")
