"""What every scenario table shares: the table base, the file header, expressions, starts."""

from __future__ import annotations

from typing import Annotated, Optional

import numpy as np
from pydantic import Field

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.params import (
    FiniteFloat,
    Int,
    NonNegativeFloat,
    Params,
    PositiveFloat,
    StrictBool,
)

__all__ = ["Table", "Header", "Text", "expression", "sample_positions", "perturb", "ScenarioError",
           "PositiveFloat", "NonNegativeFloat", "FiniteFloat", "StrictBool", "Int"]

Text = Annotated[str, Field(strict=True)]
Table = Params  # every table forbids unknown keys; every number has its rule


class ScenarioError(ValueError):
    """Invalid user input; ``str(error)`` is one line naming the key and the rule."""


class Header(Table):
    """The keys every scenario file has besides its tables."""

    name: Optional[str] = None
    description: Optional[str] = None
    seed: Int(ge=0) = 0


def expression(text: str, variables: tuple[str, ...]) -> str:
    """``text`` if the safe parser accepts it in ``variables``, else ValueError with its message."""
    try:
        parse(text, variables=variables)
    except ExpressionError as error:
        raise ValueError(str(error)) from None
    return text


def sample_positions(rng: np.random.Generator, count: int, box, min_separation: float, attempts: int = 200) -> np.ndarray:
    """``count`` points uniform in ``box`` = (xmin, xmax, ymin, ymax[, zmin, zmax]), pairwise at
    least ``min_separation`` apart (sequential rejection sampling, seeded)."""
    low, high = np.asarray(box[0::2], dtype=float), np.asarray(box[1::2], dtype=float)
    dim = len(low)
    points = np.empty((count, dim))
    placed = 0
    for _ in range(attempts):
        candidates = rng.uniform(low, high, size=(max(4 * (count - placed), 16), dim))
        for candidate in candidates:
            if placed == 0 or np.min(np.sum((points[:placed] - candidate) ** 2, axis=1)) >= min_separation**2:
                points[placed] = candidate
                placed += 1
                if placed == count:
                    return points
    raise ScenarioError(
        f"robots.count: cannot place {count} robots {min_separation:g} m apart in the start box {list(box)}"
    )


def perturb(rng: np.random.Generator, points: np.ndarray, radius: float) -> np.ndarray:
    """Each point moved by a vector drawn uniformly from the ball of ``radius`` [m] (seeded)."""
    if radius <= 0:
        return points
    count, dim = points.shape
    direction = rng.normal(size=(count, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    length = radius * rng.uniform(size=(count, 1)) ** (1.0 / dim)
    return points + direction * length
