"""Robot dynamics (block 3 of Fig. 3.1)."""

from curvetrack.dynamics.planar import (
    ClosedLoopPlant,
    DoubleIntegrator,
    SingleIntegrator,
    make_dynamics,
)

__all__ = ["ClosedLoopPlant", "DoubleIntegrator", "SingleIntegrator", "make_dynamics"]
