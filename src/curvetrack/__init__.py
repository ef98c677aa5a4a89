"""curvetrack: multi-robot curve tracking with collision avoidance.

The blocks, in import order (each imports only those before it; :mod:`curvetrack.plots` draws
what a run holds, imports only the curves, and the scenario kinds call it for their figures):

- :mod:`curvetrack.params`      the validated parameter type of every block's settings
- :mod:`curvetrack.codegen`     how symbolic blocks are evaluated: mapped, or compiled C
- :mod:`curvetrack.curves`      implicit curves alpha(x, y) = 0 and alpha1 = alpha2 = 0 in 3-D, references xi_r(t)
- :mod:`curvetrack.fields`      the parameterized law (5.6); the modulated 3-D field (3.5)-(3.15)
- :mod:`curvetrack.dynamics`    single (4.10) and double (5.12) integrators; the quadrotor (2.1); disturbances
- :mod:`curvetrack.controllers` the robust integral backstepping of Sec. 3.3
- :mod:`curvetrack.mpc`         costs (4.23)/(4.29), local and central OCPs, solver backends
- :mod:`curvetrack.admm`        the ADMM agent of Algorithm 4.1, the example of Sec. 2.6.1
- :mod:`curvetrack.sim`         the DMPC loop; the cascade's loop and its engines
- :mod:`curvetrack.scenario`    TOML scenarios -> validated settings
- :mod:`curvetrack.experiments` the scenario kinds, runs, metrics, results, sweeps, the bench
- :mod:`curvetrack.swarm`       one process per robot over Zenoh: the agents and the world
- :mod:`curvetrack.plots`, :mod:`curvetrack.cli`

Quick use::

    import curvetrack as ct
    curve = ct.curve_from_expression("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1")
    law = ct.ParameterizedFieldLaw(curve)
    velocities = law.velocity(positions, theta)          # (N, 2), (N, 2) -> (N, 2)
    result = ct.run(ct.load_scenario("scenarios/dmpc-distributed-small.toml", ["duration=5.0"]))
    result.save("runs/mine")
"""

from curvetrack.curves import (
    ExpressionError,
    PlanarCurve,
    curve_from_expression,
    named_curve,
)
from curvetrack.fields import ParameterizedFieldLaw
from curvetrack.scenario import ScenarioError, load_scenario

__version__ = "0.1.0"

__all__ = [
    "DmpcController",
    "ExpressionError",
    "ParameterizedFieldLaw",
    "PlanarCurve",
    "RunResult",
    "ScenarioError",
    "curve_from_expression",
    "load_scenario",
    "named_curve",
    "run",
]


def run(scenario, progress=None):
    """Run a validated scenario (see :func:`load_scenario`); returns a :class:`RunResult`."""
    from curvetrack.experiments.runner import run_scenario

    return run_scenario(scenario, progress=progress)


def __getattr__(name):
    if name == "RunResult":
        from curvetrack.experiments.result import RunResult

        return RunResult
    if name == "DmpcController":
        from curvetrack.dmpc.controller import DmpcController

        return DmpcController
    raise AttributeError(name)
