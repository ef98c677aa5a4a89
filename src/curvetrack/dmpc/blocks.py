"""A DMPC run's blocks, composed from a validated ``kind = "dmpc"`` scenario in one place.

:func:`compose` is the only code that reads the scenario's tables to build the DMPC side: the
curve and the law (5.6), the closed-loop plant, the OCP settings and the repulsion, the
strategy's settings, ADMM, the controller's limits, the safety filter, the communication model
and faults, the seeds, and the starts (checked against the curve). Everything downstream takes
the :class:`DmpcBlocks`: the controller (:meth:`~curvetrack.dmpc.controller.DmpcController.from_blocks`),
the simulated world (:class:`~curvetrack.sim.dmpc.DmpcWorld`), and the swarm's world and agents.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from curvetrack.admm.agent import AdmmSettings
from curvetrack.admm.network import Fault, NetworkSettings
from curvetrack.curves.checks import check_planar_curve
from curvetrack.curves.planar import curve_from_expression
from curvetrack.dmpc.strategy import ControllerLimits, DmpcLoop
from curvetrack.dynamics.planar import ClosedLoopPlant, PlantIntegration
from curvetrack.fields.planar import ParameterizedFieldLaw
from curvetrack.mpc.backends import SolverSettings
from curvetrack.mpc.costs import AvoidanceSettings, ObstacleTerms
from curvetrack.mpc.problem import OcpSettings
from curvetrack.obstacles import Obstacles, build_obstacles
from curvetrack.safety import SafetyFilter, command_bound, make_filter
from curvetrack.starts import sample_positions

__all__ = ["DmpcBlocks", "compose", "NOISE_STREAM"]

NOISE_STREAM = 1_000_003  # the noise's seed is the scenario's plus this: a stream apart from the starts'


@dataclass(frozen=True)
class DmpcBlocks:
    """A DMPC run of built blocks: the closed-loop model ``plant`` (its law holds the curve), the
    starts, the OCP, the strategy's settings (``loop``), ADMM, the controller's limits, the
    safety filter, the communication model and faults, the true plant's integration and noise.
    Python users may build one directly (every field but ``plant`` and ``initial_positions`` has
    the dissertation's default)."""

    plant: ClosedLoopPlant
    initial_positions: np.ndarray  # (N, 2), m
    initial_headings: Optional[np.ndarray] = None  # (N,) rad, unicycles (None: the plant's default)
    duration: float = 40.0  # s
    ocp: OcpSettings = OcpSettings()
    loop: DmpcLoop = DmpcLoop()
    admm: AdmmSettings = AdmmSettings()
    comm_range: float = 1.5  # R, m
    radius: float = 0.3  # r, m (collision: |xi_i - xi_j| < 2 r)
    noise_sigma: float = 0.0  # m, per measured coordinate
    integration: PlantIntegration = PlantIntegration()
    seed: int = 0  # the localisation noise's stream (a scenario's: its seed + NOISE_STREAM)
    max_neighbours: Optional[int] = None  # local problems built up front (default: count - 1, at most 10)
    time_budget: Optional[float] = None  # s per cycle for ADMM (None: no budget)
    network: NetworkSettings = NetworkSettings()  # the communication model (perfect by default)
    faults: tuple[Fault, ...] = ()
    network_seed: int = 0  # the network's stream when network.seed is not given
    safety: Optional[SafetyFilter] = None  # the safety filter between the law and the plant (None: none)
    baseline_theta: Optional[tuple[float, float]] = None  # mode "none": the theta applied (None: theta_d)
    solver: SolverSettings = SolverSettings()  # the backend that solves the problems
    obstacles: Obstacles = Obstacles()  # the [[obstacle]] tables (none by default); ocp.obstacles their OCP terms

    @property
    def count(self) -> int:
        return int(self.initial_positions.shape[0])

    @property
    def cycles(self) -> int:
        return int(round(self.duration / self.ocp.dt))

    @property
    def curve(self):
        return self.plant.law.curve


def compose(scenario) -> DmpcBlocks:
    """The blocks of a validated ``kind = "dmpc"`` scenario (:class:`~curvetrack.scenario.DmpcScenario`):
    the starts (given, or drawn from ``seed``) are checked against the curve, and a curve the
    robots cannot be guided to is refused (:class:`~curvetrack.params.ScenarioError`)."""
    robots, mpc = scenario.robots, scenario.mpc
    law = ParameterizedFieldLaw(curve_from_expression(scenario.curve.text, name=scenario.curve.name),
                                convergence=mpc.convergence)
    plant = robots.build(law)
    obstacles = build_obstacles(scenario.obstacle, scenario.obstacles, 2)
    if robots.positions is not None:
        positions = np.asarray(robots.positions, dtype=float)
    else:  # seeded starts keep half the separation clear of every obstacle (as of every other robot's centre)
        positions = sample_positions(np.random.default_rng(scenario.seed), robots.count, robots.start_box,
                                     robots.separation, clear=obstacles.clear(robots.separation / 2))
    check_planar_curve(law.curve, positions, robots.start_box)
    headings = None
    if plant.state_dim == 3:  # unicycles: given, or facing where the law sends them at theta_d
        if robots.headings is not None:
            headings = np.asarray(robots.headings, dtype=float)
        else:
            kappa = law.velocity(positions, np.tile(mpc.theta_d, (len(positions), 1)))
            headings = np.arctan2(kappa[:, 1], kappa[:, 0])
    avoidance = AvoidanceSettings.pick(mpc, scheme=mpc.avoidance, radius=robots.radius, eps_e=scenario.eps_e)
    bound = command_bound(scenario.safety, plant.command_kind, mpc.theta_max, robots.kv)
    terms = {}
    if len(obstacles):
        terms["obstacle_terms"] = ObstacleTerms(
            mode=mpc.obstacles, eta=scenario.obstacles.eta if scenario.obstacles.eta is not None else mpc.eta3,
            margin=scenario.obstacles.margin, vertices=tuple(tuple(map(tuple, b.vertices)) for b in obstacles.bodies),
            radii=tuple(b.radius for b in obstacles.bodies))
    return DmpcBlocks(
        plant=plant, initial_positions=positions, initial_headings=headings, duration=scenario.duration,
        obstacles=obstacles,
        ocp=OcpSettings.pick(mpc, avoidance=avoidance, **terms), loop=DmpcLoop.pick(mpc), admm=AdmmSettings.pick(mpc),
        comm_range=robots.range, radius=robots.radius, noise_sigma=scenario.noise.sigma,
        integration=PlantIntegration.pick(scenario.simulation), seed=scenario.seed + NOISE_STREAM,
        max_neighbours=mpc.max_neighbours, time_budget=mpc.time_budget, network=scenario.network,
        faults=tuple(scenario.fault), network_seed=scenario.seed,
        safety=make_filter(scenario.safety, robots.radius + (robots.look_ahead if plant.state_dim == 3 else 0.0),
                           robots.range, bound, plant.command_kind, obstacles=obstacles,
                           turn_rate=robots.max_turn_rate if plant.state_dim == 3 else None),
        baseline_theta=scenario.baseline.theta, solver=SolverSettings.pick(mpc),
    )
