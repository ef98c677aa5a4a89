"""Controllers: low-level laws that make a vehicle follow a reference (block 4 of Fig. 3.1)."""

from curvetrack.controllers.backstepping import (
    GAINS_5_1,
    GAINS_5_4,
    BacksteppingGains,
    ControllerState,
    ControlOutput,
    IntegralBackstepping,
    ReferenceJet,
)

__all__ = [
    "GAINS_5_1",
    "GAINS_5_4",
    "BacksteppingGains",
    "ControlOutput",
    "ControllerState",
    "IntegralBackstepping",
    "ReferenceJet",
]
