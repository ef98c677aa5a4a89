"""The parameterized (distributed) MPC of Ch. 4, composed: θ strategies, the blocks of a run, the
controller.

- :mod:`curvetrack.dmpc.strategy`     the :class:`ThetaStrategy` interface, its registry, the loop's settings
- :mod:`curvetrack.dmpc.distributed`  Algorithm 4.1: ADMM among neighbours (``mpc.mode = "distributed"``)
- :mod:`curvetrack.dmpc.centralized`  one NLP (5.8) for all robots (``"centralized"``)
- :mod:`curvetrack.dmpc.fixed`        the law at a fixed θ, a baseline (``"none"``)
- :mod:`curvetrack.dmpc.blocks`       :func:`compose`: a scenario's blocks, built in one place
- :mod:`curvetrack.dmpc.controller`   :class:`DmpcController`: a strategy, the law and the safety filter
"""

from curvetrack.dmpc.strategy import (  # noqa: I001 - the strategies register in this order
    STRATEGIES,
    ControllerLimits,
    DmpcLoop,
    Stopped,
    StrategyStep,
    ThetaStrategy,
    register,
)
from curvetrack.dmpc.distributed import DistributedMpc
from curvetrack.dmpc.centralized import CentralizedMpc
from curvetrack.dmpc.fixed import FixedTheta
from curvetrack.dmpc.blocks import DmpcBlocks, compose
from curvetrack.dmpc.controller import DmpcController

__all__ = ["STRATEGIES", "CentralizedMpc", "ControllerLimits", "DistributedMpc", "DmpcBlocks", "DmpcController",
           "DmpcLoop", "FixedTheta", "Stopped", "StrategyStep", "ThetaStrategy", "compose", "register"]
