"""Robot dynamics (block 3 of Fig. 3.1): planar integrators closed by the law, the quadrotor (2.1)."""

from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.planar import ClosedLoopPlant, DoubleIntegrator, PlanarDynamics, SingleIntegrator, make_dynamics
from curvetrack.dynamics.quadrotor import Quadrotor, QuadrotorParams, QuadState

__all__ = ["ClosedLoopPlant", "DoubleIntegrator", "ForceDisturbance", "ForcePulse", "PlanarDynamics", "QuadState",
           "Quadrotor", "QuadrotorParams", "SingleIntegrator", "make_dynamics"]
