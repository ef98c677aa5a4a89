"""Scenarios: TOML files mapped onto typed, validated settings (block 8)."""

from curvetrack.scenario.load import ScenarioError, apply_overrides, load_scenario, validate
from curvetrack.scenario.settings import DmpcScenario

__all__ = ["DmpcScenario", "ScenarioError", "apply_overrides", "load_scenario", "validate"]
