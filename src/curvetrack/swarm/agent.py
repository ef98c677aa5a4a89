"""Robot i's agent in its own process: a one-robot :class:`~curvetrack.dmpc.controller.DmpcController`
(the B = 1 use of the agent steps the simulator runs for all robots at once) whose messages go
over Zenoh (:class:`~curvetrack.swarm.links.ZenohLinks`).

Each cycle it waits for its measured state from the world, runs one MPC cycle with its
neighbours and sends its theta to the world. The theta message also carries the cycle's
record:

    [theta (2), neighbour count, fell back (0/1), messages sent, messages lost, cycle wall time [s],
     S solves, S solve times [s], S successes (0/1)]

A ``"crash"`` fault ends the process at its time, as a crash would: its liveliness token goes.
"""

from __future__ import annotations

import json
import os
import threading
import time
from typing import Callable, Optional

import numpy as np

from curvetrack.swarm.bus import (
    BLOCK,
    EndpointError,
    Inbox,
    Keys,
    Liveliness,
    check_endpoint,
    claimed,
    decode,
    encode,
    open_session,
)

__all__ = ["AgentError", "run_agent"]


class AgentError(Exception):
    """A one-line refusal of the agent (exit 2)."""


def _handshake(session, keys: Keys, inbox: Inbox, robot: int, count: int, world_alive, wait: float,
               held: list) -> threading.Event:
    """Say hello to every other agent until the run starts (its first state), and declare the
    ready token once a hello has come from each: then every directed link is up (peers find
    each other through the world, and a message sent before its link exists is lost)."""
    started = threading.Event()

    def greet() -> None:
        while not started.is_set() and not inbox.stopped:
            for other in range(count):
                if other != robot:
                    session.put(keys.hello(robot, other), b"", express=True, congestion_control=BLOCK)
            started.wait(0.05)

    thread = threading.Thread(target=greet, daemon=True)
    thread.start()
    deadline = time.monotonic() + wait
    while len(inbox.hellos - {robot}) < count - 1:
        if time.monotonic() > deadline or not world_alive[0] or inbox.stopped:
            started.set()
            raise AgentError(f"--wait: agent {robot} heard {len(inbox.hellos)} of the {count - 1} other agents in "
                             f"{wait:g} s")
        time.sleep(0.02)
    held.append(session.liveliness().declare_token(keys.ready(robot)))
    return started


def run_agent(settings, robot: int, connect: str, run: str, pace: float = 0.0, wait: float = 30.0,
              round_wait: float = 2.0, listen: Optional[str] = None, echo: Callable[[str], None] = lambda _: None) -> dict:
    """Run robot ``robot``'s agent of a validated ``kind = "dmpc"`` scenario until the world stops
    the run; returns its report (:class:`~curvetrack.swarm.links.LinkStats`). Refuses
    (:class:`AgentError`) a robot that does not exist, one already claimed by a live agent,
    a world that does not appear within ``wait`` seconds."""
    from curvetrack.admm.network import FaultSchedule
    from curvetrack.dmpc import DmpcController, compose
    from curvetrack.swarm.links import ZenohLinks

    count, mpc = settings.robots.count, settings.mpc
    if not 0 <= robot < count:
        raise AgentError(f"--robot: {robot} does not exist (robots 0..{count - 1})")
    if mpc.mode != "distributed":
        raise AgentError('mpc.mode: the swarm runs the distributed MPC (mode = "distributed")')
    try:
        check_endpoint(connect, "--connect")
        host = connect.split("/", 1)[1].rsplit(":", 1)[0] if connect.startswith(("tcp/", "udp/")) else "127.0.0.1"
        listen = check_endpoint(listen, "--listen") if listen else f"tcp/{host}:0"
        keys = Keys(run)
    except EndpointError as error:
        raise AgentError(str(error)) from None
    session = open_session(listen=[listen], connect=[connect])
    try:
        inbox = Inbox(keys)
        deadline = time.monotonic() + wait
        while not claimed(session, keys.alive_world(), timeout=0.3):
            if time.monotonic() > deadline:
                raise AgentError(f"--connect: no world of run {run!r} at {connect} after {wait:g} s")
            time.sleep(0.1)
        import zenoh

        agents = Liveliness(session, f"{keys.root}/alive/agent", inbox.notify)
        time.sleep(0.5)  # the tokens already declared arrive as the subscriber's history
        if robot in agents() or claimed(session, keys.alive_agent(robot)):
            raise AgentError(f"--robot: robot {robot} is already claimed by another agent of run {run!r}")
        world_alive = [True]

        def on_world(sample) -> None:
            world_alive[0] = sample.kind == zenoh.SampleKind.PUT
            inbox.notify()

        held = [session.liveliness().declare_subscriber(keys.alive_world(), on_world, history=True)]
        held += [session.declare_subscriber(key, inbox.handler) for key in keys.to_agent(robot)]
        held.append(session.liveliness().declare_token(keys.alive_agent(robot)))  # held while running

        blocks = compose(settings)
        plant = blocks.plant
        links = ZenohLinks(session, keys, inbox, robot, count, plant.state_dim, settings.network, mpc.dt,
                           mpc.admm_iterations, settings.fault, settings.seed, pace, round_wait, agents)
        controller = DmpcController.from_blocks(blocks, links=links)
        faults = FaultSchedule(settings.fault, count)
        echo(f"agent {robot}: ready ({len(controller.strategy.local_problems)} local problems built)")
        started = _handshake(session, keys, inbox, robot, count, world_alive, wait, held)
        echo(f"agent {robot}: hears every other agent")
        k = 0
        while True:
            got = inbox.wait({("state", k, None, robot)}, time.monotonic() + 3600.0, also=lambda: not world_alive[0])
            started.set()  # the run is on (or over): no more hellos
            if inbox.stopped or not got:
                if not world_alive[0] and not inbox.stopped:
                    echo(f"agent {robot}: the world is gone; stopping")
                break
            newest = k
            while inbox.take(("state", newest + 1, None, robot)) is not None:  # fell behind: the newest state
                newest += 1
            payload = got[("state", k, None, robot)]
            if newest > k:
                k = newest
                payload = inbox.take(("state", k, None, robot)) or payload
            if faults.active("crash", k * mpc.dt)[robot]:
                echo(f"agent {robot}: crashed (fault) at t = {k * mpc.dt:g} s")
                os._exit(0)  # as a crash: no goodbye, the liveliness token goes with the process
            state = decode(payload)
            # the rounds' schedule runs on the world's cycle: it began state[-1] s before the state
            # was sent (taken as received when it came: on one host the message takes ~0.3 ms)
            arrived = inbox.arrival(("state", k, None, robot))
            links.cycle, links.cycle_start = k, arrived - state[-1]
            state = state[:-1]
            log_size, fallbacks = len(controller.log.cycle), controller.fallbacks
            theta = controller.step(state[None, :2], state[None, 2:4] if plant.state_dim == 4 else None)
            times = np.asarray(controller.log.time[log_size:], dtype=float)
            success = np.asarray(controller.log.success[log_size:], dtype=float)
            record = [theta[0, 0], theta[0, 1], controller.last_counts[0], controller.fallbacks - fallbacks,
                      links.stats.sent_cycle, links.stats.lost_cycle, controller.cycle_times_s[-1], len(times)]
            session.put(keys.theta(k, robot), encode(np.concatenate([record, times, success])), express=True,
                        congestion_control=BLOCK)
            k += 1
        report = links.stats.report()
        report["cycles"] = controller.cycle
        session.put(keys.report(robot), json.dumps(report).encode())
        time.sleep(0.05)  # let the report leave before the session closes
        return report
    finally:
        session.close()
