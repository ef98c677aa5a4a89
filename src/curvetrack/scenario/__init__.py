"""Scenarios: TOML files mapped onto typed, validated settings (block 8)."""

from curvetrack.scenario.load import (
           ScenarioError,
           apply_overrides,
           load_scenario,
           set_values,
           validate,
)
from curvetrack.scenario.settings import (
           SCENARIOS,
           CascadeScenario,
           DmpcScenario,
           TrackingScenario,
)

__all__ = ["SCENARIOS", "CascadeScenario", "DmpcScenario", "ScenarioError", "TrackingScenario", "apply_overrides",
           "load_scenario", "set_values", "validate"]
