"""Obstacles, static and moving (the dissertation's Sec. 6.2): their geometry
(:mod:`curvetrack.obstacles.geometry`) and a scenario's built obstacles
(:mod:`curvetrack.obstacles.world`), read by the MPC's costs and constraints, the cascade's
modulation, the safety filter, the metrics and the views."""

from curvetrack.obstacles.geometry import PLANAR, SPATIAL, Body, core_distance, core_distance_sx, surface_distance
from curvetrack.obstacles.world import (
    MAX_OBSTACLES,
    MAX_VERTICES,
    Obstacles,
    ObstaclesSettings,
    ObstacleTable,
    blocked_share,
    build_obstacles,
)

__all__ = ["Body", "core_distance", "core_distance_sx", "surface_distance", "PLANAR", "SPATIAL", "Obstacles",
           "ObstaclesSettings", "ObstacleTable", "build_obstacles", "blocked_share", "MAX_OBSTACLES", "MAX_VERTICES"]
