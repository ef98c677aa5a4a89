"""External force disturbances b(t) (Tables 5.3, 5.4): a sum of per-axis pulses, unknown to the controller."""

from __future__ import annotations

from typing import Iterable, Literal

import numpy as np
from pydantic import model_validator

from curvetrack.params import FiniteFloat, NonNegativeFloat, Params, PositiveFloat

__all__ = ["ForcePulse", "ForceDisturbance"]

AXES = {"x": 0, "y": 1, "z": 2}


class ForcePulse(Params):
    """``amplitude`` [N] on inertial ``axis`` for ``start < t <= end`` [s]: ``"sin"`` is
    amplitude sin(2 pi frequency t) (t absolute, as the tables print it), ``"constant"`` is
    amplitude. Positional arguments in that order are accepted too."""

    axis: Literal["x", "y", "z"]
    shape: Literal["sin", "constant"]
    amplitude: FiniteFloat
    frequency: NonNegativeFloat = 0.0
    start: NonNegativeFloat = 0.0
    end: PositiveFloat

    def __init__(self, *args, **values):
        super().__init__(**dict(zip(type(self).model_fields, args)), **values)

    @model_validator(mode="after")
    def _interval(self):
        if not self.end > self.start:
            raise ValueError(f"end: must be after start (got start {self.start:g}, end {self.end:g})")
        return self


class ForceDisturbance:
    """b(t) (3,) [N], the same force on every vehicle; evaluation is vectorised over pulses."""

    def __init__(self, pulses: Iterable[ForcePulse] = (), scale: float = 1.0):
        """``scale`` multiplies every amplitude (a sweep over disturbance strength)."""
        self.pulses: tuple[ForcePulse, ...] = tuple(pulses)
        self.scale = float(scale)
        self._axis = np.array([AXES[p.axis] for p in self.pulses], dtype=int)
        self._sin = np.array([p.shape == "sin" for p in self.pulses], dtype=bool)
        self._amplitude = self.scale * np.array([p.amplitude for p in self.pulses], dtype=float)
        self._omega = np.array([2 * np.pi * p.frequency for p in self.pulses], dtype=float)
        self._start = np.array([p.start for p in self.pulses], dtype=float)
        self._end = np.array([p.end for p in self.pulses], dtype=float)
        self._zero = np.zeros(3)
        self._onehot = np.eye(3)[self._axis] if self.pulses else np.zeros((0, 3))  # (P, 3)

    def _values(self, times: np.ndarray, rate: bool) -> np.ndarray:
        """Each pulse's value (or its rate) at each time: (T,) -> (T, P)."""
        t = np.asarray(times, dtype=float)[:, None]
        active = (self._start < t) & (t <= self._end)
        if rate:
            return self._amplitude * np.where(self._sin, self._omega * np.cos(self._omega * t), 0.0) * active
        return self._amplitude * np.where(self._sin, np.sin(self._omega * t), 1.0) * active

    def at(self, times: np.ndarray) -> np.ndarray:
        """b at many times: (T,) -> (T, 3)."""
        if not self.pulses:
            return np.zeros((len(np.atleast_1d(times)), 3))
        return self._values(np.atleast_1d(times), rate=False) @ self._onehot

    def rate_at(self, times: np.ndarray) -> np.ndarray:
        """db/dt at many times: (T,) -> (T, 3) [N/s], inside the pulses (the steps at their edges are not included)."""
        if not self.pulses:
            return np.zeros((len(np.atleast_1d(times)), 3))
        return self._values(np.atleast_1d(times), rate=True) @ self._onehot

    def __call__(self, t: float) -> np.ndarray:
        return self.at(np.array([t]))[0] if self.pulses else self._zero

    def rate(self, t: float) -> np.ndarray:
        """db/dt (3,) [N/s] at one time (see :meth:`rate_at`)."""
        return self.rate_at(np.array([t]))[0] if self.pulses else self._zero

    def bound(self) -> float:
        """max over t and axes of |b_i(t)| (the varpi of (3.64)), an upper bound from the amplitudes."""
        if not self.pulses:
            return 0.0
        return float(max(np.bincount(self._axis, weights=np.abs(self._amplitude), minlength=3)))
