"""The high-level law of the cascade (Sec. 3.2): field (3.5) modulated by (3.11), saturated (3.15)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, NamedTuple, Optional

import numpy as np

from curvetrack.curves.spatial import Curve3D
from curvetrack.codegen import CompileError
from curvetrack.fields.compiled import CompiledField
from curvetrack.fields.modulation import (Modulation, ModulationSettings, collision_distance, directed_pairs,
                                          emergency_stop, modulate)
from curvetrack.fields.spatial import combine, field_terms, saturate
from curvetrack.params import Params, PositiveFloat
from curvetrack.starts import prepare_pairs

__all__ = ["FieldCommand", "FieldSettings", "ModulatedField", "ObstacleRule"]


class FieldSettings(ModulationSettings):
    """The modulation's constants (Defs. 3.3-3.7) plus ``v_max`` [m/s], the saturation (3.15),
    and ``avoidance`` (False sets every modulation function to 1)."""

    v_max: PositiveFloat = 0.4
    avoidance: bool = True  # lax, as scenario files have always read it ("no" is False)


class ObstacleRule(Params):
    """How the field keeps clear of obstacles (docs/explanation/obstacles.md): ``"modulation"``
    (each obstacle a participant of the modulation that never yields) or ``"repulsion"`` (the
    text's Sec. 6.2 proposal: a repulsion field from each obstacle added to (3.5), of ``gain``
    [m/s] at r~ from its surface, falling quadratically to 0 at range R; default gain v_max)."""

    cascade: Literal["modulation", "repulsion"] = "modulation"
    gain: Optional[PositiveFloat] = None


class FieldCommand(NamedTuple):
    """The commanded velocities ``velocity`` (N, 3) [m/s] (after (3.15)), the unsaturated ``raw``
    (N, 3), the surface values ``alpha`` (N, 2) and the modulation."""

    velocity: np.ndarray
    raw: np.ndarray
    alpha: np.ndarray
    modulation: Modulation


@dataclass(frozen=True)
class ModulatedField:
    """u_i (3.5) for N robots with collision-avoidance modulation and the saturation (3.15).

    ``compiled``: evaluated as generated C (:mod:`curvetrack.fields.compiled`) when the curve is
    a CasADi function and there is a C compiler, else on arrays; both give the same bits."""

    curve: Curve3D
    settings: FieldSettings = FieldSettings()
    obstacles: object = None  # curvetrack.obstacles.Obstacles (3-D): participants that never yield
    obstacle_rule: ObstacleRule = ObstacleRule()
    compiled: bool = True
    _kernels: dict = field(default_factory=dict, repr=False, compare=False)  # "field": CompiledField or None

    def command(self, positions: np.ndarray, t: float) -> FieldCommand:
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        kernel = self._kernel()
        if kernel is not None:  # the compiled kernel saturates too
            velocity, raw, alpha, modulation = self._compiled_command(kernel, positions, t)
        else:
            terms = field_terms(self.curve, positions, t)
            alpha, velocity = terms.surfaces.alpha, None
            if self.settings.avoidance:
                modulation = modulate(positions, alpha, terms.circulation, self.settings)
            else:
                ones = np.ones(len(positions))
                modulation = Modulation(ones, ones, ones, ones, np.zeros(len(positions), dtype=int))
            raw = combine(terms, modulation.mu, modulation.lam, modulation.varrho, modulation.iota)
        if self.obstacles is not None and len(self.obstacles):
            if self.obstacle_rule.cascade == "repulsion":
                raw = raw + self._repulsion(positions, t)
            else:
                raw = _without_approach(self._obstacle_factors(positions, t), raw)
            velocity = None  # the changed raw velocity saturated below
        if velocity is None:
            velocity = saturate(raw, self.settings.v_max)
        return FieldCommand(velocity, raw, alpha, modulation)

    def prepare(self, count: int = 0) -> None:
        """Build (or load) the compiled field, and load the neighbour search of ``count`` robots,
        now rather than at the first command (a loop's timing leaves its set-up out)."""
        self._kernel()
        if self.settings.avoidance:
            prepare_pairs(count)

    def _kernel(self) -> Optional[CompiledField]:
        if not self.compiled:
            return None
        if "field" not in self._kernels:
            surfaces = getattr(self.curve, "surfaces_function", None)
            try:
                self._kernels["field"] = CompiledField(surfaces) if surfaces is not None else None
            except CompileError:  # no C compiler: the same formulas on arrays
                self._kernels["field"] = None
        return self._kernels["field"]

    def _compiled_command(self, kernel: CompiledField, positions: np.ndarray, t: float):
        if self.settings.avoidance:
            i, j = directed_pairs(positions, self.settings.range)
        else:  # no pairs: every product 1
            i = j = np.empty(0, dtype=np.intp)
        surfaces, raw, velocity, mods = kernel(positions, t, i, j, self.settings)
        modulation = Modulation(*mods.T, neighbours=np.bincount(i, minlength=len(positions)))
        return velocity, raw, surfaces[:, 0:2], modulation

    def _obstacle_factors(self, positions: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Each obstacle as a participant of the modulation that never yields (Sec. 6.2's
        extension, docs/explanation/obstacles.md): to a robot it is a neighbour whose centre lies
        where its surface is nearest, as far beyond it as a robot's augmented radius, so (3.8)-(3.9)
        give delta and delta* of the distance s + r~ (s: the signed distance of the robot's centre
        from the surface); their product (N, O) (1 beyond range R) and the outward normals (N, O, 3)."""
        signed, normal = self.obstacles.distances(positions, t)
        equivalent = signed + self.settings.augmented_radius
        factor = np.abs(collision_distance(equivalent, self.settings)) * np.abs(emergency_stop(equivalent, self.settings))
        return np.where(signed <= self.settings.range, factor, 1.0), normal


    def _repulsion(self, positions: np.ndarray, t: float) -> np.ndarray:
        """The repulsion fields (N, 3): from each obstacle within range R of the vehicle's centre,
        gain ((R - s) / (R - r~))^2 along the outward normal, capped at the gain within r~."""
        signed, normal = self.obstacles.distances(positions, t)
        settings = self.settings
        gain = self.obstacle_rule.gain if self.obstacle_rule.gain is not None else settings.v_max
        span = settings.range - settings.augmented_radius
        weight = np.clip((settings.range - signed) / span, 0.0, 1.0) ** 2 if span > 0 else (signed < settings.range)
        return gain * np.einsum("no,nok->nk", weight, normal)


def _without_approach(near: tuple[np.ndarray, np.ndarray], velocity: np.ndarray) -> np.ndarray:
    """What is left of the approach: the velocity's component along each obstacle's inward normal
    multiplied by delta delta* (0 within r~ + epsilon of the surface); the rest — along the
    surface, away from it — kept, so that converging to the curve goes round an obstacle in the way
    and no robot is held against one. Obstacles in turn (a few), never a loop over robots."""
    factor, normal = near
    out = np.array(velocity, dtype=float)
    for o in range(factor.shape[1]):
        approach = np.minimum(np.einsum("nk,nk->n", normal[:, o], out), 0.0)
        out -= ((1.0 - factor[:, o]) * approach)[:, None] * normal[:, o]
    return out
