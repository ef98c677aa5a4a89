"""What every scenario table shares: the table base, the file header, expressions, starts."""

from __future__ import annotations

from typing import Optional

import numpy as np

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.params import (
    FiniteFloat,
    Int,
    Name,
    NonNegativeFloat,
    Params,
    PositiveFloat,
    ScenarioError,
    StrictBool,
    Text,
)
from curvetrack.obstacles import MAX_OBSTACLES, PLANAR, SPATIAL, ObstaclesSettings, ObstacleTable, build_obstacles
from curvetrack.safety.barrier import SafetySettings
from curvetrack.starts import packing_bound, perturb, sample_positions, starts_in_contact

__all__ = ["Table", "Header", "Text", "Starts", "expression", "sample_positions", "packing_bound", "starts_in_contact", "perturb",
           "ScenarioError", "SafetyTable", "check_safety_margin", "ObstacleTable", "ObstaclesTable", "check_obstacles",
           "PositiveFloat", "NonNegativeFloat", "FiniteFloat", "StrictBool", "Int"]

Table = Params  # every table forbids unknown keys; every number has its rule


class Header(Table):
    """The keys every scenario file has besides its tables."""

    name: Optional[Name] = None
    description: Optional[Text] = None
    seed: Int(ge=0) = 0  # at most 1e9, as every number


def expression(text: str, variables: tuple[str, ...]) -> str:
    """``text`` if the safe parser accepts it in ``variables``, else ValueError with its message."""
    try:
        parse(text, variables=variables)
    except ExpressionError as error:
        raise ValueError(str(error)) from None
    return text


class Starts:
    """What a ``[robots]`` table of starts shares (a mixin: its ``count``, ``radius``,
    ``positions`` and ``min_separation`` are the table's own fields): the separation of seeded
    starts (default 2 radius + 0.2 m) and the checks of given starts."""

    @property
    def separation(self) -> float:
        return self.min_separation if self.min_separation is not None else 2 * self.radius + 0.2

    def _check_count(self) -> None:
        if self.positions is not None and len(self.positions) != self.count:
            raise ValueError(f"positions: {len(self.positions)} given for count = {self.count}")

    def _check_apart(self, bodies: str) -> None:
        """ValueError unless the separation and the given starts keep ``bodies`` out of contact."""
        if self.min_separation is not None and self.min_separation < 2 * self.radius:
            raise ValueError(f"min_separation: must be at least 2 radius = {2 * self.radius:g} m ({bodies} would "
                             "start in collision)")
        problem = starts_in_contact(self.positions, self.radius) if self.positions is not None else None
        if problem:
            raise ValueError(problem)


class SafetyTable(SafetySettings):
    """``[safety]``: the safety filter between the guidance law and the plant (docs/explanation/safety.md)."""


def check_safety_margin(safety: SafetySettings, radius: float, comm_range: float, look_ahead: float = 0.0) -> None:
    """ValueError (``safety.margin``) if 2 radius + margin (unicycles: 2 (radius + look_ahead) +
    margin, the filter's distance between the points ahead) does not stay below the range."""
    reach = 2 * (radius + look_ahead) + safety.margin
    sensed = safety.reach(comm_range)
    if safety.active and not reach < sensed:
        what = "2 (radius + look_ahead) + margin" if look_ahead else "2 radius + margin"
        where = (f"safety.sensing_range = {sensed:g} m" if safety.sensing_range is not None
                 else f"robots.range = {comm_range:g} m")
        raise ValueError(f"safety.margin: {what} = {reach:g} m must be less than {where}")


class ObstaclesTable(ObstaclesSettings):
    """``[obstacles]``: what the robots know of the ``[[obstacle]]`` tables (each kind adds how
    its robots keep clear; docs/explanation/obstacles.md)."""


def check_obstacles(tables: list, dim: int, end: float, step: float, radius: float, positions=None) -> None:
    """ValueError naming the key unless the ``[[obstacle]]`` tables suit a run in ``dim``
    dimensions: their shapes, their paths (and velocities, accelerations) finite at every
    multiple of ``step`` up to ``end`` [s] (the times the run evaluates them at), and no given
    start inside or touching one (closer than ``radius`` to its surface)."""
    if len(tables) > MAX_OBSTACLES:
        raise ValueError(f"obstacle: {len(tables)} tables; at most {MAX_OBSTACLES}")
    allowed = PLANAR if dim == 2 else SPATIAL
    for k, table in enumerate(tables):
        if table.shape not in allowed:
            where = "in the plane" if dim == 2 else "in 3-D"
            raise ValueError(f'obstacle.shape: item {k}: "{table.shape}" is not a shape {where} (use '
                             f'{" or ".join(repr(a) for a in allowed)})')
    if not tables:
        return
    obstacles = build_obstacles(tables, ObstaclesSettings(), dim)
    times = np.arange(int(round(end / step)) + 1) * step
    for k, path in enumerate(obstacles.paths):
        if path is None:
            continue
        jets = [values[:, k] for values in obstacles.motion(times)]  # centre, velocity, acceleration
        bad = ~np.all(np.isfinite(np.concatenate(jets, axis=1)), axis=1)
        if bad.any():
            raise ValueError(f"obstacle.path: item {k}: not finite at t = {float(times[np.argmax(bad)]):g} s")
    if positions is not None and len(positions):
        signed = obstacles.distances(np.asarray(positions, dtype=float)[:, :dim], 0.0)[0]
        robot, which = np.unravel_index(np.argmin(signed), signed.shape)
        if signed[robot, which] < radius:
            raise ValueError(f"robots.positions: robot {robot} starts inside or touching obstacle {which} (its centre "
                             f"{signed[robot, which]:.3g} m from the surface, radius {radius:g} m)")
