"""The safety filter between a guidance law's command and the plant: decentralized safety
barrier certificates (:mod:`curvetrack.safety.barrier`) and the batched QPs that apply them
(:mod:`curvetrack.safety.filter`)."""

from curvetrack.safety.barrier import SafetySettings, barrier_row, neighbour_pairs
from curvetrack.safety.filter import (
    FilterCounts,
    FilterResult,
    SafetyFilter,
    command_bound,
    default_bounds,
    make_filter,
)

__all__ = ["SafetySettings", "barrier_row", "neighbour_pairs", "SafetyFilter", "FilterResult", "FilterCounts",
           "default_bounds", "make_filter", "command_bound"]
