"""One process per robot: the distributed MPC's agents and the world that simulates their
bodies, exchanging Algorithm 4.1's messages over Zenoh (docs/swarm.md).

- :mod:`curvetrack.swarm.bus`       a Zenoh session kept on this host, key expressions, payloads, an inbox
- :mod:`curvetrack.swarm.links`     :class:`ZenohLinks`: robot i's messages, the ``Links`` the controller's cycle calls
- :mod:`curvetrack.swarm.agent`     robot i's agent process (a one-robot :class:`~curvetrack.dmpc.controller.DmpcController`)
- :mod:`curvetrack.swarm.world`     the world process (:class:`~curvetrack.sim.dmpc.DmpcWorld`: plant, contacts, record)
- :mod:`curvetrack.swarm.launch`    ``curvetrack swarm``: a world and N agents started on this host
"""
