"""Validated parameter types: the base every block's settings derive from.

Each block (a vehicle, a controller, a field, an OCP) declares its parameters once, with their
units, defaults and rules, as a frozen :class:`Params` model beside the code that uses them.
The scenario tables (:mod:`curvetrack.scenario`) are built from these same models, so a default
or a rule is written in one place; a bad value is refused at construction with the field's
name (pydantic's ``ValidationError``), and in a scenario file as one line naming the key.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

__all__ = ["Params", "ScenarioError", "PositiveFloat", "NonNegativeFloat", "FiniteFloat", "StrictBool", "Vector3", "PositiveVector3",
           "Int", "whole_multiple", "MAX_MAGNITUDE", "MIN_POSITIVE", "Length", "MAX_TEXT", "Text", "Name",
           "control_characters", "is_control", "escaped"]

# strict=True: a TOML string "12" is refused where a number is expected (ints pass as floats).
# No quantity of these systems needs a magnitude beyond MAX_MAGNITUDE; larger ones (1e308)
# overflow in the squares and exponentials of the fields and costs, so they are refused.
MAX_MAGNITUDE = 1e9
# and no positive quantity needs less than MIN_POSITIVE (the smallest here: the rotor drag
# coefficient, 1.7e-7); smaller ones (1e-311) underflow to 0 in the squares.
MIN_POSITIVE = 1e-12


class ScenarioError(ValueError):
    """Invalid user input; ``str(error)`` is one line naming the key and the rule."""


def _not_tiny(value: float) -> float:
    if value < MIN_POSITIVE:
        raise ValueError(f"must be at least {MIN_POSITIVE:g} (got {value:g}; smaller values underflow)")
    return value


PositiveFloat = Annotated[float, Field(strict=True, gt=0, le=MAX_MAGNITUDE, allow_inf_nan=False),
                          AfterValidator(_not_tiny)]
# A size of a robot [m]: at least a micrometre, so that its square (r^2, 4 r^2) stays normal.
Length = Annotated[float, Field(strict=True, gt=0, le=MAX_MAGNITUDE, allow_inf_nan=False),
                   AfterValidator(lambda v: v if v >= 1e-6 else _too_small_length(v))]


def _too_small_length(value: float) -> float:
    raise ValueError(f"must be at least 1e-06 m (got {value:g})")
NonNegativeFloat = Annotated[float, Field(strict=True, ge=0, le=MAX_MAGNITUDE, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(strict=True, ge=-MAX_MAGNITUDE, le=MAX_MAGNITUDE, allow_inf_nan=False)]
StrictBool = Annotated[bool, Field(strict=True)]
Vector3 = tuple[FiniteFloat, FiniteFloat, FiniteFloat]
PositiveVector3 = tuple[PositiveFloat, PositiveFloat, PositiveFloat]


def Int(**rules: Any):  # noqa: N802 - reads as a type in annotations
    """A strict integer with pydantic ``Field`` rules (``gt``, ``le``, ...); its magnitude at
    most MAX_MAGNITUDE unless the rules bound it more tightly (seeds too: docs/reference/limits.md)."""
    if not {"le", "lt"} & set(rules):
        rules["le"] = int(MAX_MAGNITUDE)
    if not {"ge", "gt"} & set(rules):
        rules["ge"] = -int(MAX_MAGNITUDE)
    return Annotated[int, Field(strict=True, **rules)]


# Text a user writes (expressions, names, descriptions): at most MAX_TEXT characters, and none
# of the characters that drive a terminal or reorder what it shows (C0 and C1 controls, DEL, the
# bidirectional overrides) — a name is printed, and "\x1b]0;...\x07" would retitle the window.
MAX_TEXT = 10000
_BIDI = {0x200E, 0x200F, 0x202A, 0x202B, 0x202C, 0x202D, 0x202E, 0x2066, 0x2067, 0x2068, 0x2069}


def is_control(char: str) -> bool:
    """A C0 or C1 control, DEL or a bidirectional override: what must not reach a terminal raw."""
    code = ord(char)
    return code < 0x20 or 0x7F <= code <= 0x9F or code in _BIDI


def escaped(char: str) -> str:
    """A character as its escape: "\\x1b", "\\n", "\\u202e"."""
    return char.encode("unicode_escape").decode("ascii") if ord(char) < 0x100 else f"\\u{ord(char):04x}"


def control_characters(text: str, allowed: str = "") -> list[str]:
    """The control characters of ``text`` (but those in ``allowed``), as escapes: ["\\x1b"]."""
    return list(dict.fromkeys(escaped(char) for char in text if is_control(char) and char not in allowed))


def _text(allowed: str):
    def check(value: str) -> str:
        bad = control_characters(value, allowed)
        if bad:
            raise ValueError(f"holds control characters ({', '.join(bad)}); "
                             + ("only tabs and line breaks are allowed" if allowed else "a name is one line of text"))
        return value

    return AfterValidator(check)


Text = Annotated[str, Field(strict=True, max_length=MAX_TEXT), _text("\t\n\r")]  # descriptions, expressions
Name = Annotated[str, Field(strict=True, max_length=MAX_TEXT), _text("")]  # one line: names, labels


def whole_multiple(value: float, unit: float, tolerance: float = 1e-9) -> bool:
    """Is ``value`` a whole number of ``unit`` (up to round-off)?"""
    ratio = value / unit
    if not abs(ratio) < 1e15:  # also inf, nan: beyond any whole count of steps we run
        return False
    return abs(ratio - round(ratio)) <= tolerance * max(1.0, ratio)


class Params(BaseModel):
    """Frozen, validated parameters: unknown names are refused, every value has its rule."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=False)

    def replace(self, **changes: Any):
        """A validated copy with ``changes`` applied (``model_copy`` would skip the rules)."""
        return type(self).model_validate({**dict(self), **changes})

    @classmethod
    def pick(cls, source: BaseModel, **changes: Any):
        """This type built from the fields of ``source`` (a scenario table) that it declares."""
        values = {name: getattr(source, name) for name in cls.model_fields if name in type(source).model_fields}
        return cls.model_validate({**values, **changes})
