"""Obstacles of a scenario: the ``[[obstacle]]`` and ``[obstacles]`` tables, and the built
:class:`Obstacles` every block reads (the MPC's costs and constraints, the cascade's modulation,
the safety filter, the metrics, the views).

An obstacle is a body (:class:`~curvetrack.obstacles.geometry.Body`) and a motion of its centre:
static, a constant ``velocity``, or a ``path`` (one expression of t per coordinate, through the
curves' safe parser). Its velocity and acceleration are the path's exact derivatives (CasADi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional, Sequence

import casadi as ca
import numpy as np
from pydantic import Field, field_validator, model_validator

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.obstacles.geometry import Body, surface_distance
from curvetrack.params import FiniteFloat, Name, Params, PositiveFloat

__all__ = ["blocked_share", "ObstacleTable", "ObstaclesSettings", "Obstacles", "build_obstacles", "MAX_OBSTACLES", "MAX_VERTICES"]

MAX_OBSTACLES = 64  # [[obstacle]] tables per scenario (docs/reference/limits.md)
MAX_VERTICES = 32  # vertices of one polygon
Shape = Literal["circle", "polygon", "sphere", "cylinder", "box"]


def _convex_ccw(vertices: np.ndarray) -> np.ndarray:
    """The vertices counter-clockwise if they are a simple, strictly convex polygon; else ValueError."""
    edge = np.roll(vertices, -1, axis=0) - vertices
    if np.any(np.linalg.norm(edge, axis=1) <= 1e-9):
        raise ValueError("two consecutive vertices coincide")
    turn = edge[:, 0] * np.roll(edge, -1, axis=0)[:, 1] - edge[:, 1] * np.roll(edge, -1, axis=0)[:, 0]
    if np.all(turn > 0) or np.all(turn < 0):
        angles = np.arctan2(turn, np.einsum("ij,ij->i", edge, np.roll(edge, -1, axis=0)))
        if abs(abs(np.sum(angles)) - 2 * math.pi) < 1e-6:  # one full turn: simple (a star turns twice)
            return vertices if turn[0] > 0 else vertices[::-1].copy()
        raise ValueError("the polygon intersects itself (its edges turn more than once around)")
    raise ValueError("the polygon is not convex (its edges turn both ways, or three vertices are collinear)")


class ObstacleTable(Params):
    """One ``[[obstacle]]``: ``shape`` and its keys — ``"circle"`` (``center`` [x, y], ``radius``),
    ``"polygon"`` (``vertices``, convex, in either order), ``"sphere"`` (``center`` [x, y, z],
    ``radius``), ``"cylinder"`` (vertical: ``center`` [x, y], ``radius``, ``z`` [bottom, top]),
    ``"box"`` (``center`` [x, y, z], ``size`` [sx, sy, sz]); static, or moving with ``velocity``
    [m/s] (constant) or ``path`` (one expression of t per coordinate of the centre: 2 in the
    plane and for the cylinder, 3 for a sphere or a box; a polygon's centre is its centroid);
    ``name`` for the figures and reports (default "obstacle k")."""

    shape: Shape
    name: Optional[Name] = Field(None, max_length=100)
    center: Optional[list[FiniteFloat]] = None
    radius: Optional[PositiveFloat] = None
    vertices: Optional[list[tuple[FiniteFloat, FiniteFloat]]] = Field(None, max_length=MAX_VERTICES)
    z: Optional[tuple[FiniteFloat, FiniteFloat]] = None
    size: Optional[tuple[PositiveFloat, PositiveFloat, PositiveFloat]] = None
    velocity: Optional[list[FiniteFloat]] = None
    path: Optional[list[str]] = None

    @property
    def coordinates(self) -> int:
        """How many coordinates its centre has (and its velocity and path)."""
        return 2 if self.shape in ("circle", "polygon", "cylinder") else 3

    @field_validator("path")
    @classmethod
    def _safe_path(cls, value):
        if value is None:
            return value
        for text in value:  # the parser refuses text beyond its own length limit
            try:
                parse(text, variables=("t",))
            except ExpressionError as error:
                raise ValueError(str(error)) from None
        return value

    @model_validator(mode="after")
    def _keys_of_its_shape(self):
        shape, n = self.shape, self.coordinates
        keys = {"circle": {"radius"}, "polygon": {"vertices"}, "sphere": {"radius"}, "cylinder": {"radius", "z"},
                "box": {"size"}}[shape]
        for key in ("radius", "vertices", "z", "size"):
            given = getattr(self, key) is not None
            if key in keys and not given:
                raise ValueError(f"{key}: required for shape = \"{shape}\"")
            if key not in keys and given:
                raise ValueError(f"{key}: not a key of shape = \"{shape}\"")
        if shape == "polygon":
            if self.center is not None:
                raise ValueError("center: a polygon's centre is its vertices' centroid (give 'vertices' only)")
            if len(self.vertices) < 3:
                raise ValueError(f"vertices: a polygon needs at least 3 (got {len(self.vertices)})")
            try:
                _convex_ccw(np.asarray(self.vertices, dtype=float))
            except ValueError as error:
                raise ValueError(f"vertices: {error}") from None
        elif self.path is None and self.center is None:
            raise ValueError(f"center: required for shape = \"{shape}\" (or give its 'path')")
        elif self.path is not None and self.center is not None:
            raise ValueError("center: give 'center' or 'path' (the path's value at t = 0 is the centre), not both")
        if self.center is not None and len(self.center) != n:
            raise ValueError(f"center: shape = \"{shape}\" has {n} coordinates (got {len(self.center)})")
        if self.z is not None and not self.z[0] < self.z[1]:
            raise ValueError("z: must be [bottom, top] with bottom < top")
        if self.velocity is not None and self.path is not None:
            raise ValueError("velocity: give 'velocity' or 'path', not both")
        for key in ("velocity", "path"):
            value = getattr(self, key)
            if value is not None and len(value) != n:
                raise ValueError(f"{key}: shape = \"{shape}\" has {n} coordinates (got {len(value)})")
        return self

    def body(self) -> Body:
        if self.shape == "circle":
            return Body("circle", radius=self.radius)
        if self.shape == "polygon":
            vertices = _convex_ccw(np.asarray(self.vertices, dtype=float))
            return Body("polygon", vertices=vertices - _centroid(vertices))
        if self.shape == "sphere":
            return Body("sphere", radius=self.radius)
        if self.shape == "cylinder":
            return Body("cylinder", radius=self.radius, half=np.array([0.0, 0.0, (self.z[1] - self.z[0]) / 2]))
        return Body("box", half=np.asarray(self.size, dtype=float) / 2)

    def start(self) -> np.ndarray:
        """The centre at t = 0 without a path (with one: the path's value, :class:`Obstacles`)."""
        if self.shape == "polygon":
            return _centroid(np.asarray(self.vertices, dtype=float))
        centre = np.asarray(self.center if self.center is not None else np.zeros(self.coordinates), dtype=float)
        if self.shape == "cylinder":
            return np.array([centre[0], centre[1], (self.z[0] + self.z[1]) / 2])
        return centre


def _centroid(vertices: np.ndarray) -> np.ndarray:
    """The area centroid of a simple polygon."""
    x, y = vertices[:, 0], vertices[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2
    return np.array([np.sum((x + xn) * cross), np.sum((y + yn) * cross)]) / (6 * area)


class ObstaclesSettings(Params):
    """What the robots know of the obstacles: ``sensing_range`` [m]: a robot knows an obstacle
    in a cycle when its centre is within this distance of the obstacle's surface at the cycle's
    start, and then knows the obstacle's motion over the horizon (default: every robot knows
    every obstacle; docs/explanation/obstacles.md)."""

    sensing_range: Optional[PositiveFloat] = None


@dataclass(frozen=True)
class Obstacles:
    """The built obstacles of a run: ``bodies`` and their motions, ``names``; ``dim`` 2 or 3.

    Empty when the scenario has none (``len(obstacles) == 0``): every block then does exactly
    what it did without obstacles."""

    bodies: tuple[Body, ...] = ()
    starts: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (O, dim) centres at t = 0 (no path)
    velocities: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (O, dim) constant velocities
    paths: tuple[Optional[tuple[str, ...]], ...] = ()
    names: tuple[str, ...] = ()
    dim: int = 2
    sensing_range: Optional[float] = None
    _functions: dict = field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.bodies)

    @property
    def moving(self) -> np.ndarray:
        """(O,) bool: the obstacles that move."""
        return np.array([p is not None or bool(np.any(v != 0)) for p, v in zip(self.paths, self.velocities)],
                        dtype=bool)

    def _path(self, k: int, count: int) -> ca.Function:
        """Obstacle k's path, velocity and acceleration, mapped over ``count`` times (built once)."""
        key = ("path", k, count)
        if key not in self._functions:
            t = ca.SX.sym("t")
            exprs = [parse(text, variables=("t",)).to_casadi({"t": t}) for text in self.paths[k]]
            if self.bodies[k].shape == "cylinder":  # the path moves x, y; the height stays
                exprs.append(ca.SX(self.starts[k, 2]))
            centre = ca.vertcat(*exprs)
            speed = ca.jacobian(centre, t)
            self._functions[key] = ca.Function("path", [t], [centre, speed, ca.jacobian(speed, t)]).map(count)
        return self._functions[key]

    def _evaluate(self, times: np.ndarray, which: int) -> np.ndarray:
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.empty((len(times), len(self), self.dim))
        for k in range(len(self)):  # a loop over obstacles (a few), never over robots
            if self.paths[k] is not None:
                with np.errstate(all="ignore"):
                    out[:, k] = np.asarray(self._path(k, len(times))(times[None, :])[which]).T
            elif which == 0:
                out[:, k] = self.starts[k] + times[:, None] * self.velocities[k]
            elif which == 1:
                out[:, k] = self.velocities[k]
            else:
                out[:, k] = 0.0
        return out

    def motion(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The centres, their velocities and accelerations (T, O, dim) each at ``times`` (T,)."""
        return self._evaluate(times, 0), self._evaluate(times, 1), self._evaluate(times, 2)

    def centres(self, times) -> np.ndarray:
        """The centres (T, O, dim) at ``times`` (T,) [s]."""
        return self._evaluate(times, 0)

    def velocity(self, t: float) -> np.ndarray:
        """The centres' velocities (O, dim) at t."""
        return self._evaluate(np.array([t]), 1)[0]

    def acceleration(self, t: float) -> np.ndarray:
        """The centres' accelerations (O, dim) at t."""
        return self._evaluate(np.array([t]), 2)[0]

    def distances(self, points: np.ndarray, t: float, centres: Optional[np.ndarray] = None
                  ) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances (N, O) of points (N, dim) from every obstacle's surface at t (or with
        the given ``centres`` (O, dim)), and the outward normals (N, O, dim)."""
        points = np.asarray(points, dtype=float).reshape(-1, self.dim)
        centres = self.centres([t])[0] if centres is None else centres
        signed = np.empty((len(points), len(self)))
        normals = np.empty((len(points), len(self), self.dim))
        for k, body in enumerate(self.bodies):
            signed[:, k], normals[:, k] = surface_distance(points, body, centres[k])
        return signed, normals

    def distances_at(self, points: np.ndarray, times) -> np.ndarray:
        """Signed distances (T, N, O) of points (T, N, dim) from every obstacle's surface, those
        of row k at ``times[k]``: all times at once (a loop over the obstacles only)."""
        points = np.asarray(points, dtype=float)
        steps, count = points.shape[:2]
        flat = points.reshape(-1, self.dim)
        centres = self.centres(times)  # (T, O, dim)
        out = np.empty((steps * count, len(self)))
        for k, body in enumerate(self.bodies):
            out[:, k] = surface_distance(flat, body, np.repeat(centres[:, k], count, axis=0))[0]
        return out.reshape(steps, count, len(self))

    def sensed(self, points: np.ndarray, t: float) -> np.ndarray:
        """(N, O) bool: the obstacles each robot at ``points`` knows at t (``sensing_range``)."""
        if self.sensing_range is None:
            return np.ones((len(points), len(self)), dtype=bool)
        return self.distances(points, t)[0] <= self.sensing_range

    def clear(self, clearance: float, t: float = 0.0):
        """The ``clear`` test of :func:`~curvetrack.starts.sample_positions`: candidates at least
        ``clearance`` [m] from every obstacle's surface at t (None without obstacles)."""
        if not len(self):
            return None
        return lambda points: np.all(self.distances(points[:, : self.dim], t)[0] >= clearance, axis=1)

    def horizon(self, points: np.ndarray, t: float, dt: float, steps: int) -> tuple[np.ndarray, np.ndarray]:
        """What robots at ``points`` (B, 2) know for an MPC cycle starting at t: the obstacles'
        centres at t + k dt, k = 0..steps, (B, O, steps+1, 2) (the same for every robot), and
        which they know (B, O) as 0/1 (:meth:`sensed` at t)."""
        centres = self.centres(t + dt * np.arange(steps + 1)).transpose(1, 0, 2)  # (O, K+1, 2)
        count = len(points)
        return np.broadcast_to(centres, (count, *centres.shape)), self.sensed(points, t).astype(float)

    def outline(self, k: int, centre: np.ndarray, points: int = 48) -> np.ndarray:
        """Obstacle k's outline in the plane (P, 2) with its centre at ``centre`` (for drawing;
        a 3-D body: its footprint seen from above)."""
        body = self.bodies[k]
        c = np.asarray(centre, dtype=float)[:2]
        if body.shape == "polygon":
            return np.vstack([body.vertices, body.vertices[:1]]) + c
        if body.shape == "box":
            hx, hy = body.half[:2]
            return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]]) + c
        angle = np.linspace(0, 2 * np.pi, points)
        return c + body.radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)


def build_obstacles(tables: Sequence[ObstacleTable], settings: ObstaclesSettings = ObstaclesSettings(),
                    dim: int = 2) -> Obstacles:
    """The :class:`Obstacles` of a scenario's ``[[obstacle]]`` tables in ``dim`` dimensions."""
    bodies, starts, velocities, paths, names = [], [], [], [], []
    for k, table in enumerate(tables):
        body = table.body()
        start = table.start()
        velocity = np.zeros(dim)
        if table.velocity is not None:
            velocity[: len(table.velocity)] = table.velocity
        bodies.append(body)
        starts.append(start[:dim])
        velocities.append(velocity)
        paths.append(tuple(table.path) if table.path is not None else None)
        names.append(table.name or f"obstacle {k}")
    out = Obstacles(tuple(bodies), np.array(starts, dtype=float).reshape(-1, dim),
                    np.array(velocities, dtype=float).reshape(-1, dim), tuple(paths), tuple(names), dim,
                    settings.sensing_range)
    if any(p is not None for p in paths):  # the path's value at t = 0 is the centre
        first = out.centres([0.0])[0]
        starts = out.starts.copy()
        for k, p in enumerate(paths):
            if p is not None:
                starts[k] = first[k]
        out = Obstacles(out.bodies, starts, out.velocities, out.paths, out.names, dim, out.sensing_range)
    return out





def blocked_share(lines: list, obstacles: Obstacles, radius: float, times) -> np.ndarray:
    """The share of the curve (polylines (M, dim), by arc length) that a robot of ``radius`` on
    it could not occupy — its centre closer than the radius to an obstacle's surface — at each of
    ``times`` (T,): (T,) in [0, 1] (zeros without obstacles)."""
    times = np.atleast_1d(np.asarray(times, dtype=float))
    if not len(obstacles) or not lines:
        return np.zeros(len(times))
    mids = np.concatenate([(line[1:] + line[:-1]) / 2 for line in lines])[:, : obstacles.dim]
    lengths = np.concatenate([np.linalg.norm(np.diff(line, axis=0), axis=1) for line in lines])
    total = lengths.sum()
    if not total > 0:
        return np.zeros(len(times))
    if not obstacles.moving.any():  # the same at every time
        return np.full(len(times), float(lengths[np.any(obstacles.distances(mids, 0.0)[0] < radius, axis=1)].sum() / total))
    blocked = np.any(obstacles.distances_at(np.broadcast_to(mids, (len(times), *mids.shape)), times) < radius, axis=2)
    return blocked @ lengths / total
