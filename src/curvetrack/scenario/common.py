"""What every scenario table shares: the table base, the file header, expressions, starts."""

from __future__ import annotations

from typing import Annotated, Optional

from pydantic import Field

from curvetrack.curves.expr import ExpressionError, parse
from curvetrack.params import (
    FiniteFloat,
    Int,
    NonNegativeFloat,
    Params,
    PositiveFloat,
    ScenarioError,
    StrictBool,
)
from curvetrack.safety.barrier import SafetySettings
from curvetrack.starts import packing_bound, perturb, sample_positions, starts_in_contact

__all__ = ["Table", "Header", "Text", "expression", "sample_positions", "packing_bound", "starts_in_contact", "perturb",
           "ScenarioError", "SafetyTable", "check_safety_margin",
           "PositiveFloat", "NonNegativeFloat", "FiniteFloat", "StrictBool", "Int"]

Text = Annotated[str, Field(strict=True, max_length=10000)]
Table = Params  # every table forbids unknown keys; every number has its rule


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


class SafetyTable(SafetySettings):
    """``[safety]``: the safety filter between the guidance law and the plant (docs/safety.md)."""


def check_safety_margin(safety: SafetySettings, radius: float, comm_range: float) -> None:
    """ValueError (``safety.margin``) if 2 radius + margin does not stay below the range."""
    if safety.active and not 2 * radius + safety.margin < comm_range:
        raise ValueError(f"safety.margin: 2 radius + margin = {2 * radius + safety.margin:g} m must be less than "
                         f"robots.range = {comm_range:g} m")
