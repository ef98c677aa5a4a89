"""The high-level law of the cascade (Sec. 3.2): field (3.5) modulated by (3.11), saturated (3.15)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from curvetrack.curves.spatial import Curve3D
from curvetrack.fields.modulation import Modulation, ModulationSettings, modulate
from curvetrack.fields.spatial import combine, field_terms, saturate
from curvetrack.params import PositiveFloat

__all__ = ["FieldCommand", "FieldSettings", "ModulatedField"]


class FieldSettings(ModulationSettings):
    """The modulation's constants (Defs. 3.3-3.7) plus ``v_max`` [m/s], the saturation (3.15),
    and ``avoidance`` (False sets every modulation function to 1)."""

    v_max: PositiveFloat = 0.4
    avoidance: bool = True  # lax, as scenario files have always read it ("no" is False)


class FieldCommand(NamedTuple):
    """The commanded velocities ``velocity`` (N, 3) [m/s] (after (3.15)), the unsaturated ``raw``
    (N, 3), the surface values ``alpha`` (N, 2) and the modulation."""

    velocity: np.ndarray
    raw: np.ndarray
    alpha: np.ndarray
    modulation: Modulation


@dataclass(frozen=True)
class ModulatedField:
    """u_i (3.5) for N robots with collision-avoidance modulation and the saturation (3.15)."""

    curve: Curve3D
    settings: FieldSettings = FieldSettings()

    def command(self, positions: np.ndarray, t: float) -> FieldCommand:
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        terms = field_terms(self.curve, positions, t)
        if self.settings.avoidance:
            modulation = modulate(positions, terms.surfaces.alpha, terms.circulation, self.settings)
        else:
            ones = np.ones(len(positions))
            modulation = Modulation(ones, ones, ones, ones, np.zeros(len(positions), dtype=int))
        raw = combine(terms, modulation.mu, modulation.lam, modulation.varrho, modulation.iota)
        velocity = saturate(raw, self.settings.v_max)
        return FieldCommand(velocity, raw, terms.surfaces.alpha, modulation)
