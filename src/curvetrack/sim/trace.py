"""What every simulation loop records: the shared fields of the DMPC and the cascade traces."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Trace"]


@dataclass(kw_only=True)
class Trace:
    """Samples at t (T,): ``position``, ``velocity`` (T, N, d) true states; ``min_pair_distance``
    (T,) the closest pair over the integration steps since the previous sample (at t = 0 the
    start; inf below two robots); ``collision_pairs`` the pairs (i, j), i < j, ever closer than
    r_i + r_j at any integration step, sorted, and ``first_contact_s`` "i-j" -> the time of each
    one's first contact; ``wall_time_s`` the loop's wall time; ``interrupted`` when stopped early
    (the arrays hold the finished samples); ``contact_distance`` r_i + r_j."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    min_pair_distance: np.ndarray
    collision_pairs: list[tuple[int, int]]
    first_contact_s: dict[str, float]
    wall_time_s: float
    interrupted: bool = False
    contact_distance: float | None = None  # r_i + r_j [m]: what the contacts are counted against

    @property
    def min_margin(self) -> float | None:
        """The closest approach of any two robots over every integration step, minus the contact
        distance [m] (negative: they touched); None below two robots or without a contact distance."""
        closest = self.closest_pair_distance
        return None if closest is None or self.contact_distance is None else closest - self.contact_distance

    @property
    def robots(self) -> int:
        return int(self.position.shape[1]) if self.position.ndim == 3 else 0

    @property
    def closest_pair_distance(self) -> float | None:
        """The closest any two robots came over the run [m]; None below two robots."""
        finite = self.min_pair_distance[np.isfinite(self.min_pair_distance)]
        return float(finite.min()) if len(finite) else None
