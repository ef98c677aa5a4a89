"""curvetrack."""
