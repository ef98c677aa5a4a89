"""ORCA (optimal reciprocal collision avoidance; van den Berg, Guy, Lin & Manocha, ISRR 2011) as
a safety layer between the law and single-integrator robots, through RVO2, the authors' library,
in its Python binding ``pyrvo`` (pybind11 over RVO2 2.0; wheels for CPython 3.8-3.13 on Linux,
macOS and Windows, released 2025: the maintained binding on the package index; the older
``rvo2`` / ``Python-RVO2`` bindings have no wheels and no release for years).

Each call is one ORCA step: every robot's preferred velocity is the law's command, its current
velocity the command it was given at the previous call (zero at the first), its radius r plus
half ``safety.margin`` (so that a pair keeps 2r + margin, as the barrier filter does), its
neighbours those within ``robots.range`` (at most ``safety.neighbours``), the time horizon
``safety.time_horizon`` and the speed bound ``max_speed``. RVO2 computes in single precision: a
new velocity within its round-off of the preferred one is returned as the preferred one,
unchanged, bit for bit.

RVO2's interface sets and reads one agent at a time, so a call is a Python loop over the robots:
6-13 µs per robot and call in sweeps/baselines.toml (its ``compute_ms_per_robot_cycle``, 0.06-0.13
ms over a cycle's 10 sub-steps; the barrier filter's vectorised QPs: 0.02-0.04 ms). It serves the
baseline comparisons, where N is 12 or 20.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from curvetrack.safety.barrier import SafetySettings
from curvetrack.safety.filter import FilterResult

__all__ = ["OrcaFilter", "orca_polygons"]

CIRCLE_SIDES = 16  # a circle is given to RVO2 as the regular polygon around it


def orca_polygons(obstacles, grow: float = 0.0) -> list[np.ndarray]:
    """The static obstacles as RVO2 polygons (counter-clockwise), each grown by ``grow`` [m] (the
    filter passes half the margin: RVO2 keeps the agent's radius r + margin / 2 from an edge, so a
    robot keeps r + margin from the obstacle itself); a circle as the regular 16-gon
    circumscribed about it."""
    out = []
    for k, body in enumerate(obstacles.bodies):
        centre = obstacles.starts[k, :2]
        if len(body.vertices) == 1:
            angle = (np.arange(CIRCLE_SIDES) + 0.5) * 2 * np.pi / CIRCLE_SIDES
            reach = (body.radius + grow) / np.cos(np.pi / CIRCLE_SIDES)
            out.append(centre + reach * np.stack([np.cos(angle), np.sin(angle)], 1))
            continue
        v = body.vertices
        edge = np.roll(v, -1, axis=0) - v
        normal = np.stack([edge[:, 1], -edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1, keepdims=True)
        before = np.roll(normal, 1, axis=0)  # the edge into each vertex
        miter = (before + normal) / (1 + np.einsum("ij,ij->i", before, normal))[:, None]
        out.append(centre + v + grow * miter)
    return out

ROUND_OFF = 1e-6  # m/s, relative to max(1, |v|): RVO2's single-precision arithmetic


@dataclass
class OrcaFilter:
    """ORCA for robots of radius ``radius`` [m] (planar, single integrators: the command is a
    velocity), neighbours within ``comm_range``, speed at most ``bound`` [m/s]. Called like
    :class:`~curvetrack.safety.filter.SafetyFilter`."""

    settings: SafetySettings
    radius: float
    comm_range: float
    bound: float
    command: str = "velocity"
    dim: int = 2
    obstacles: object = None  # curvetrack.obstacles.Obstacles, static: RVO2's own polygon obstacles
    _simulator: object = field(default=None, repr=False)
    _previous: Optional[np.ndarray] = field(default=None, repr=False)
    _step: Optional[float] = field(default=None, repr=False)

    def __post_init__(self):
        if self.command != "velocity" or self.dim != 2:
            raise ValueError('safety.filter: "orca" works on planar velocities (single integrators); use "cbf"')
        import pyrvo  # noqa: F401  (fail here, at set-up, if the binding is missing)

    def _make(self, n: int, step: float) -> None:
        import pyrvo

        tau = float(self.settings.time_horizon)
        self._simulator = pyrvo.RVOSimulator(float(step), float(self.comm_range), int(self.settings.neighbours), tau,
                                             tau, float(self.radius + self.settings.margin / 2), float(self.bound))
        for _ in range(n):
            self._simulator.add_agent((0.0, 0.0))
        if self.obstacles is not None and len(self.obstacles):
            for polygon in orca_polygons(self.obstacles, self.settings.margin / 2):
                self._simulator.add_obstacle([tuple(map(float, v)) for v in polygon])
            self._simulator.process_obstacles()
        self._previous, self._step = np.zeros((n, 2)), step

    def __call__(self, positions: np.ndarray, commands: np.ndarray, velocities: Optional[np.ndarray] = None,
                 step: Optional[float] = None, t: float = 0.0) -> FilterResult:
        """New velocities (N, 2) for the preferred ones ``commands`` of robots at ``positions``;
        ``step`` [s] is how long they are held (RVO2's time step; default 0.01 s)."""
        positions = np.asarray(positions, dtype=float)
        commands = np.asarray(commands, dtype=float)
        n = positions.shape[0]
        step = 0.01 if step is None or step <= 0 else float(step)
        if self._simulator is None or self._previous.shape[0] != n or self._step != step:
            self._make(n, step)
        finite = np.all(np.isfinite(positions), axis=1) & np.all(np.isfinite(commands), axis=1)
        simulator, previous = self._simulator, self._previous
        for i in range(n):
            p = positions[i] if finite[i] else (1e9 * (i + 1), 1e9)  # far away: no one's neighbour
            simulator.set_agent_position(i, (float(p[0]), float(p[1])))
            simulator.set_agent_velocity(i, (float(previous[i, 0]), float(previous[i, 1])))
            v = commands[i] if finite[i] else (0.0, 0.0)
            simulator.set_agent_pref_velocity(i, (float(v[0]), float(v[1])))
        simulator.do_step()
        out = np.array([simulator.get_agent_velocity(i).to_tuple() for i in range(n)], dtype=float)
        counts = np.array([simulator.get_agent_num_agent_neighbors(i) for i in range(n)], dtype=np.int32)
        scale = np.maximum(1.0, np.linalg.norm(commands, axis=1, keepdims=True))
        same = np.all(np.abs(out - commands) <= ROUND_OFF * scale, axis=1) & finite
        out[same] = commands[same]
        status = np.where(same, 0, 1).astype(np.int32)
        out[~finite], status[~finite] = 0.0, 3  # a non-finite input: the robot stops
        self._previous = out.copy()
        return FilterResult(out, status, counts)
