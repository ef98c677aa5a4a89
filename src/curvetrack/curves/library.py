"""The dissertation's curves, by name (Sec. 5.2): quartic (5.5) small and big, star (5.13)."""

from __future__ import annotations

from curvetrack.curves.planar import PlanarCurve, curve_from_expression

__all__ = ["quartic", "star", "circle", "ellipse", "NAMED_CURVES", "named_curve"]


def quartic(a: float, b: float, c: float) -> str:
    """(5.5): a x^4 + b x^2 y^2 + c y^4 - 1."""
    sign = "-" if b < 0 else "+"
    return f"{a!r}*x**4 {sign} {abs(b)!r}*x**2*y**2 + {c!r}*y**4 - 1"


def star(a0: float, a1: float, a2: float, a3: float, c: float) -> str:
    """(5.13): a0 y^6 + a1 x^2 y^4 + a2 x^4 y^2 + a3 x^6 - c^6."""
    return f"{a0!r}*y**6 + {a1:g}*x**2*y**4 + {a2:g}*x**4*y**2 + {a3!r}*x**6 - {c!r}**6"


def circle(radius: float) -> str:
    return f"x**2 + y**2 - {radius!r}**2"


def ellipse(a: float, b: float) -> str:
    return f"(x/{a!r})**2 + (y/{b!r})**2 - 1"


#: Name -> expression text; a scenario may say ``[curve] name = "quartic-small"``.
NAMED_CURVES: dict[str, str] = {
    "quartic-small": quartic(0.5, -0.6, 0.3),
    "quartic-big": quartic(0.125, -0.15, 0.075),
    "star": star(0.05, 4.0, 4.0, 0.05, 1.7),
    "circle": circle(2.0),
    "ellipse": ellipse(3.0, 2.0),
}


def named_curve(name: str) -> PlanarCurve:
    if name not in NAMED_CURVES:
        raise KeyError(f"unknown curve {name!r} (known: {', '.join(NAMED_CURVES)})")
    return curve_from_expression(NAMED_CURVES[name], name=name)
