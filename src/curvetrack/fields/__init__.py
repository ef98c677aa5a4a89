"""Vector fields and guidance laws (block 2 of Fig. 3.1)."""

from curvetrack.fields.cascade import FieldCommand, FieldSettings, ModulatedField
from curvetrack.fields.modulation import Modulation, ModulationSettings, modulate
from curvetrack.fields.planar import GuidanceLaw2D, ParameterizedFieldLaw
from curvetrack.fields.spatial import FieldTerms, field_terms, saturate

__all__ = [
    "FieldCommand",
    "FieldSettings",
    "FieldTerms",
    "GuidanceLaw2D",
    "Modulation",
    "ModulatedField",
    "ModulationSettings",
    "ParameterizedFieldLaw",
    "field_terms",
    "modulate",
    "saturate",
]
