"""Vector fields and guidance laws (block 2 of Fig. 3.1)."""

from curvetrack.fields.planar import GuidanceLaw2D, ParameterizedFieldLaw

__all__ = ["GuidanceLaw2D", "ParameterizedFieldLaw"]
