"""The high-level law of the cascade (Sec. 3.2): field (3.5) modulated by (3.11), saturated (3.15)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from curvetrack.curves.spatial import Curve3D
from curvetrack.fields.modulation import Modulation, ModulationSettings, modulate
from curvetrack.fields.spatial import combine, field_terms, saturate

__all__ = ["FieldCommand", "ModulatedField"]


class FieldCommand(NamedTuple):
    """The commanded velocities ``velocity`` (N, 3) [m/s] (after (3.15)), the unsaturated ``raw``
    (N, 3), the surface values ``alpha`` (N, 2) and the modulation."""

    velocity: np.ndarray
    raw: np.ndarray
    alpha: np.ndarray
    modulation: Modulation


@dataclass(frozen=True)
class ModulatedField:
    """u_i (3.5) for N robots with collision-avoidance modulation; ``v_max`` [m/s] (3.15)
    (``inf`` disables the saturation); ``avoidance = False`` sets every modulation function to 1."""

    curve: Curve3D
    settings: ModulationSettings = ModulationSettings()
    v_max: float = 0.4
    avoidance: bool = True

    def command(self, positions: np.ndarray, t: float) -> FieldCommand:
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        terms = field_terms(self.curve, positions, t)
        if self.avoidance:
            modulation = modulate(positions, terms.surfaces.alpha, terms.circulation, self.settings)
        else:
            ones = np.ones(len(positions))
            modulation = Modulation(ones, ones, ones, ones, np.zeros(len(positions), dtype=int))
        raw = combine(terms, modulation.mu, modulation.lam, modulation.varrho, modulation.iota)
        velocity = saturate(raw, self.v_max) if np.isfinite(self.v_max) else raw
        return FieldCommand(velocity, raw, terms.surfaces.alpha, modulation)
