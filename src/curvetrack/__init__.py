"""curvetrack: multi-robot curve tracking with collision avoidance.

The blocks, in import order (each imports only those before it):

- :mod:`curvetrack.params`      the validated parameter type of every block's settings; ``ScenarioError``
- :mod:`curvetrack.codegen`     how symbolic blocks are evaluated: mapped, or compiled C
- :mod:`curvetrack.starts`      seeded starts in a box, pairwise apart
- :mod:`curvetrack.curves`      implicit curves alpha(x, y) = 0 and alpha1 = alpha2 = 0 in 3-D, references xi_r(t)
- :mod:`curvetrack.safety`      the safety filter between a law's command and the plant
- :mod:`curvetrack.fields`      the parameterized law (5.6); the modulated 3-D field (3.5)-(3.15)
- :mod:`curvetrack.views`       figures, HTML reports, videos and tables of what a result holds
- :mod:`curvetrack.dynamics`    single (4.10) and double (5.12) integrators; the quadrotor (2.1); disturbances
- :mod:`curvetrack.controllers` the robust integral backstepping of Sec. 3.3
- :mod:`curvetrack.mpc`         costs (4.23)/(4.29), local and central OCPs, solver backends
- :mod:`curvetrack.admm`        the ADMM agent of Algorithm 4.1 and its links, the example of Sec. 2.6.1
- :mod:`curvetrack.dmpc`        theta strategies (fixed, centralized, distributed), a run's blocks, DmpcController
- :mod:`curvetrack.sim`         the DMPC loop; the cascade's loop and its engines
- :mod:`curvetrack.scenario`    TOML scenarios -> validated settings; the shipped scenarios and sweeps
- :mod:`curvetrack.experiments` the scenario kinds, runs, typed metrics and results
- :mod:`curvetrack.studies`     sweeps, saved results, the bench
- :mod:`curvetrack.swarm`       one process per robot over Zenoh: the agents and the world
- :mod:`curvetrack.cli`         the command line

Quick use::

    import curvetrack as ct
    curve = ct.curve_from_expression("0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1")
    law = ct.ParameterizedFieldLaw(curve)
    velocities = law.velocity(positions, theta)          # (N, 2), (N, 2) -> (N, 2)
    result = ct.run(ct.load_scenario("dmpc-distributed-small", ["duration=5.0"]))
    result.save("runs/mine")
    frame = result.to_pandas()                           # a row per sample and robot
"""

from curvetrack.curves import (
    ExpressionError,
    PlanarCurve,
    curve_from_expression,
    named_curve,
)
from curvetrack.fields import ParameterizedFieldLaw
from curvetrack.scenario import ScenarioError, load_scenario
from curvetrack.starts import sample_positions

__version__ = "0.1.0"

__all__ = [
    "BacksteppingStepper",
    "DmpcController",
    "ExpressionError",
    "ParameterizedFieldLaw",
    "PlanarCurve",
    "RunResult",
    "ScenarioError",
    "SweepResult",
    "compose",
    "curve_from_expression",
    "load",
    "load_scenario",
    "markdown",
    "named_curve",
    "run",
    "sample_positions",
]


def run(scenario, progress=None):
    """Run a validated scenario (see :func:`load_scenario`); returns a :class:`RunResult`."""
    from curvetrack.experiments.runner import run_scenario

    return run_scenario(scenario, progress=progress)


def load(directory):
    """The run or the sweep saved in ``directory`` (:func:`curvetrack.studies.saved.load`)."""
    from curvetrack.studies.saved import load as load_saved

    return load_saved(directory)


def markdown(results) -> str:
    """Markdown tables of (directory, result) pairs (:func:`curvetrack.studies.saved.markdown`)."""
    from curvetrack.studies.saved import markdown as tables

    return tables(results)


_LAZY = {"RunResult": ("curvetrack.experiments.result", "RunResult"),
         "SweepResult": ("curvetrack.studies.sweep", "SweepResult"),
         "DmpcController": ("curvetrack.dmpc.controller", "DmpcController"),
         "BacksteppingStepper": ("curvetrack.controllers.backstepping", "BacksteppingStepper"),
         "compose": ("curvetrack.dmpc.blocks", "compose")}


def __getattr__(name):
    if name in _LAZY:  # imported when first asked for: they pull in the solvers, dask, ...
        import importlib

        module, attribute = _LAZY[name]
        return getattr(importlib.import_module(module), attribute)
    raise AttributeError(name)
