"""Typed, validated scenario settings, one module per system: a TOML file maps onto these models.

- :mod:`curvetrack.scenario.dmpc`: ``kind = "dmpc"`` (Ch. 4, Sec. 5.2);
- :mod:`curvetrack.scenario.cascade`: ``kind = "cascade"`` and ``kind = "tracking"`` (Ch. 3, Sec. 5.1);
- :mod:`curvetrack.scenario.common`: what they share.

Every table forbids unknown keys; every number has its rule (the blocks' own parameter types
carry most of them); errors are reported as one line naming the dotted key and the rule
(:class:`~curvetrack.scenario.common.ScenarioError`), never as a traceback.
"""

from __future__ import annotations

from pydantic import BaseModel

from curvetrack.scenario.cascade import (
    CascadeScenario,
    ControllerSettings,
    DisturbanceSettings,
    PlantSettings,
    QuadRobotSettings,
    QuadScenario,
    QuadSimulationSettings,
    ReferenceSettings,
    SpaceCurveSettings,
    TrackingScenario,
    VehicleSettings,
)
from curvetrack.scenario.dmpc import (
    CurveSettings,
    DmpcScenario,
    MpcSettings,
    NoiseSettings,
    RobotSettings,
    SimulationSettings,
)

__all__ = [
    "SCENARIOS",
    "CurveSettings",
    "RobotSettings",
    "MpcSettings",
    "NoiseSettings",
    "SimulationSettings",
    "DmpcScenario",
    "CascadeScenario",
    "TrackingScenario",
    "QuadScenario",
    "ControllerSettings",
    "PlantSettings",
    "DisturbanceSettings",
    "QuadRobotSettings",
    "QuadSimulationSettings",
    "ReferenceSettings",
    "SpaceCurveSettings",
    "VehicleSettings",
]

SCENARIOS: dict[str, type[BaseModel]] = {
    model.model_fields["kind"].default: model for model in (DmpcScenario, CascadeScenario, TrackingScenario)
}
