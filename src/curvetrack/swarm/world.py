"""The world process of a swarm run: the true plant of every robot
(:class:`~curvetrack.sim.dmpc.DmpcWorld`, the code the in-process simulator runs), its
measured states sent to the agents each cycle, their thetas received and applied, and the
record — the same trace as ``curvetrack run`` plus ``network.json``.

At ``pace`` > 0 a cycle lasts ``mpc.dt / pace`` of wall time: a theta not in by then is a
missed cycle (the robot keeps its last theta). At ``pace`` = 0 the world waits for every live
agent. An agent whose liveliness token goes (its process died) is stopped where it is from
that cycle on, and the time is recorded.
"""

from __future__ import annotations

import json
import time
from typing import Callable, Optional

import numpy as np

from curvetrack.experiments.metrics import percentiles_ms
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

__all__ = ["WorldError", "run_world"]


class WorldError(Exception):
    """A one-line refusal or failure of the world (exit 2)."""


def run_world(settings, config, listen: str, run: str, pace: float = 0.0, wait: float = 60.0,
              progress: Optional[Callable[[int, int], None]] = None, should_stop: Optional[Callable[[], bool]] = None,
              echo: Callable[[str], None] = lambda _: None, agent_timeout: float = 60.0):
    """Run the world of a validated ``kind = "dmpc"`` scenario (``config`` its built blocks) at
    ``listen`` until every cycle is done (or ``should_stop()``); returns (trace, network report)."""
    from curvetrack.sim.dmpc import DmpcWorld

    try:
        check_endpoint(listen, "--listen")
        keys = Keys(run)
    except EndpointError as error:
        raise WorldError(str(error)) from None
    count, dt = config.initial_positions.shape[0], config.ocp.dt
    try:
        session = open_session(listen=[listen])
    except Exception as error:  # zenoh.ZError: the endpoint cannot be bound
        raise WorldError(f"--listen: cannot listen on {listen}: {str(error).splitlines()[0]}") from None
    try:
        if claimed(session, keys.alive_world(), timeout=0.3):
            raise WorldError(f"--run: a world of run {run!r} is already running")
        inbox = Inbox(keys)
        agents = Liveliness(session, f"{keys.root}/alive/agent", inbox.notify)
        ready = Liveliness(session, f"{keys.root}/alive/ready", inbox.notify)
        held = [session.declare_subscriber(f"{keys.root}/k/*/theta/*", inbox.handler),  # noqa: F841 - kept declared
                session.declare_subscriber(f"{keys.root}/report/*", inbox.handler),
                session.liveliness().declare_token(keys.alive_world())]
        began = time.monotonic()
        while len(ready()) < count:  # every agent hears every other (swarm.agent._handshake)
            if time.monotonic() - began > wait:
                raise WorldError(f"--wait: only {len(ready())} of {count} agents were ready within {wait:g} s "
                                 f"({len(agents())} appeared)")
            if should_stop is not None and should_stop():
                raise KeyboardInterrupt
            time.sleep(0.05)
        echo(f"world: {count} agents connected in {time.monotonic() - began:.1f} s")

        world = DmpcWorld(config)
        theta = np.tile(np.asarray(config.ocp.theta_d, dtype=float), (count, 1))
        solve = {"cycle": [], "robot": [], "iteration": [], "time": [], "success": []}
        fallbacks, missed, latencies, lost_rows, crashes = 0, 0, [], [], []
        sent_total = 0
        stopped_at: dict[int, float] = {}
        start = time.perf_counter()
        interrupted = False
        try:
            clock = time.monotonic()
            for k in range(config.cycles):
                # at real time cycle k starts k periods after the first (no drift from the sleeps),
                # or now if the world is behind, and the schedule goes on from there
                cycle_began = time.monotonic()
                if pace > 0 and cycle_began - (clock + k * dt / pace) > 0.1 * dt / pace:
                    clock = cycle_began - k * dt / pace
                scheduled = clock + k * dt / pace if pace > 0 else cycle_began
                alive = agents()
                for robot in range(count):
                    if robot not in alive and robot not in stopped_at:
                        stopped_at[robot] = k * dt
                        world.stopped_from[robot] = k * dt
                        crashes.append({"robot": robot, "stopped_at_t": k * dt,
                                        "noticed_unix_s": agents.died.get(robot)})
                        echo(f"world: agent {robot} is gone; its robot stops at t = {k * dt:g} s")
                measured = world.measure()
                for robot in sorted(alive):  # with the time since the cycle began, for the agents' round schedule
                    sent = np.append(measured[robot], time.monotonic() - scheduled)
                    session.put(keys.state(k, robot), encode(sent), express=True, congestion_control=BLOCK)
                deadline = scheduled + dt / pace if pace > 0 else cycle_began + agent_timeout
                wanted = {("theta", k, None, robot) for robot in alive}
                stop = should_stop if should_stop is not None else (lambda: False)
                got = inbox.wait(wanted, deadline, also=lambda: stop() or not alive.issubset(agents()))
                if stop():  # Ctrl-C: this cycle is dropped, the finished ones are saved
                    interrupted = True
                    break
                latencies.append(time.monotonic() - cycle_began)
                counts = np.zeros(count, dtype=int)
                lost = np.zeros(count, dtype=int)
                for (_, _, _, robot), payload in got.items():
                    values = decode(payload)
                    theta[robot] = values[:2]
                    counts[robot], fallbacks = int(values[2]), fallbacks + int(values[3])
                    sent_total += int(values[4])
                    lost[robot] = int(values[5])
                    solves = int(values[7])
                    times, success = values[8:8 + solves], values[8 + solves:8 + 2 * solves]
                    solve["cycle"] += [k] * solves
                    solve["robot"] += [robot] * solves
                    solve["iteration"] += list(range(solves))
                    solve["time"] += times.tolist()
                    solve["success"] += (success > 0.5).tolist()
                missed += len(wanted) - len(got)
                lost_rows.append(lost)
                world.advance(theta.copy(), counts)
                if progress is not None:
                    progress(world.completed, config.cycles)
                if should_stop is not None and should_stop():
                    interrupted = world.completed < config.cycles
                    break
                if pace > 0:
                    time.sleep(max(0.0, clock + (k + 1) * dt / pace - time.monotonic()))
        except KeyboardInterrupt:
            interrupted = True
        wall = time.perf_counter() - start
        session.put(keys.stop(), b"")
        reports: dict[int, dict] = {}
        wanted_reports = {("report", None, None, robot) for robot in agents()}
        for (_, _, _, robot), payload in inbox.wait(wanted_reports, time.monotonic() + 3.0).items():
            reports[robot] = json.loads(payload.decode())
        done = world.completed
        presumed = np.full(count, np.nan)
        for report in reports.values():
            for robot, t in report.get("presumed_dead", {}).items():
                robot = int(robot)
                presumed[robot] = t if np.isnan(presumed[robot]) else min(presumed[robot], t)
        trace = world.trace(
            wall, interrupted,
            solve_cycle=np.asarray(solve["cycle"], dtype=int), solve_robot=np.asarray(solve["robot"], dtype=int),
            solve_iteration=np.asarray(solve["iteration"], dtype=int),
            solve_time_s=np.asarray(solve["time"], dtype=float),
            solve_success=np.asarray(solve["success"], dtype=bool),
            solve_status=["success" if ok else "failure" for ok in solve["success"]], solve_batched=False,
            fallbacks=fallbacks, cycle_time_s=np.asarray(latencies[:done], dtype=float),
            messages_sent=sent_total, messages_lost=np.array(lost_rows[:done], dtype=int).reshape(done, count),
            presumed_dead=presumed,
        )
        messages = sum(r["sent"] for r in reports.values())
        network = {
            "run": run, "listen": listen, "pace": pace, "cycles": done, "robots": count,
            "cycle_latency_ms": {key: value for key, value in percentiles_ms(latencies[:done]).items() if key != "mean"},
            "missed_thetas": int(missed),
            "messages_per_cycle": messages / done if done else None,
            "bytes_per_cycle": sum(r["bytes_sent"] for r in reports.values()) / done if done else None,
            "crashes": crashes,
            "agents": {str(robot): reports.get(robot, {"crashed": True}) for robot in range(count)},
        }
        return trace, network
    finally:
        session.close()
