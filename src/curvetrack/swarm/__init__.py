"""One process per robot: the distributed MPC's agents and the world that simulates their
bodies, exchanging Algorithm 4.1's messages over Zenoh (docs: the swarm explanation).

- :mod:`curvetrack.swarm.messages`  the messages, typed: one codec per kind, a version byte
- :mod:`curvetrack.swarm.bus`       a Zenoh session kept on this host, key expressions, an inbox
- :mod:`curvetrack.swarm.links`     :class:`ZenohLinks`: robot i's messages, the ``Links`` the controller's cycle calls
- :mod:`curvetrack.swarm.agent`     robot i's agent process (a one-robot :class:`~curvetrack.dmpc.controller.DmpcController`)
- :mod:`curvetrack.swarm.world`     the world (:class:`~curvetrack.sim.dmpc.DmpcWorld`: plant, contacts, record)
- :mod:`curvetrack.swarm.launch`    ``curvetrack swarm``: the world here and N agent processes on this host
"""

from curvetrack.params import ScenarioError

__all__ = ["SwarmError", "check_swarm"]


class SwarmError(Exception):
    """A one-line refusal or failure of a swarm's process (exit 2)."""


def check_swarm(settings) -> None:
    """:class:`~curvetrack.params.ScenarioError` unless ``settings`` is a distributed DMPC
    scenario: the swarm runs Algorithm 4.1, one process per robot."""
    if settings.kind != "dmpc":
        raise ScenarioError('kind: the swarm runs the distributed MPC (kind = "dmpc")')
    if settings.mpc.mode != "distributed":
        raise ScenarioError('mpc.mode: the swarm runs the distributed MPC (mode = "distributed")')
