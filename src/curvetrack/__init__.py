"""curvetrack: multi-robot curve tracking with collision avoidance.

The blocks, in import order (each imports only those before it; `RunResult.plot` calls :mod:`curvetrack.plots` lazily):

- :mod:`curvetrack.curves`      implicit curves alpha(x, y) = 0 from safe user text
- :mod:`curvetrack.fields`      the parameterized vector-field law (5.6)
- :mod:`curvetrack.dynamics`    single (4.10) and double (5.12) integrators closed by the law
- :mod:`curvetrack.mpc`         costs (4.23)/(4.29), local and central OCPs, solver backends
- :mod:`curvetrack.admm`        the ADMM agent of Algorithm 4.1, the example of Sec. 2.6.1
- :mod:`curvetrack.sim`         the DMPC closed loop
- :mod:`curvetrack.scenario`    TOML scenarios -> validated settings
- :mod:`curvetrack.experiments` runs, metrics, results, sweeps
- :mod:`curvetrack.plots`, :mod:`curvetrack.cli`

Quick use::

    import curvetrack as ct
    curve = ct.curve_from_expression("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1")
    law = ct.ParameterizedFieldLaw(curve)
    velocities = law.velocity(positions, theta)          # (N, 2), (N, 2) -> (N, 2)
    result = ct.run(ct.load_scenario("scenarios/dmpc-distributed-small.toml", ["duration=5.0"]))
    result.save("runs/mine")
"""

from curvetrack.curves import ExpressionError, PlanarCurve, curve_from_expression, named_curve
from curvetrack.fields import ParameterizedFieldLaw
from curvetrack.scenario import ScenarioError, load_scenario

__version__ = "0.1.0"

__all__ = [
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
    raise AttributeError(name)
