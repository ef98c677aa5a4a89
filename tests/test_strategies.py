"""θ strategies: one interface, three implementations registered by ``mpc.mode``, and a fourth
that drops in without touching them; the composition of a scenario's blocks in one place."""

from __future__ import annotations

import numpy as np
import pytest

import curvetrack as ct
from curvetrack.dmpc import STRATEGIES, DmpcController, StrategyStep, ThetaStrategy, compose, register
from curvetrack.dmpc.strategy import Footprint, neighbour_counts
from curvetrack.scenario import ScenarioError, load_scenario

SMALL = "dmpc-distributed-small"


def test_the_three_strategies_are_registered_in_the_order_the_refusal_lists_them():
    assert list(STRATEGIES)[:3] == ["distributed", "centralized", "none"]
    with pytest.raises(ScenarioError, match="mpc.mode: unknown value 'bogus'; input should be 'distributed', "
                                            "'centralized' or 'none'"):
        load_scenario(SMALL, ['mpc.mode="bogus"'])


@pytest.mark.parametrize("mode, kind", [("distributed", "DistributedMpc"), ("centralized", "CentralizedMpc"),
                                        ("none", "FixedTheta")])
def test_the_controller_composes_the_strategy_the_mode_names(mode, kind):
    scenario = load_scenario(SMALL, [f'mpc.mode="{mode}"', 'mpc.solver="fast"', "duration=0.5"])
    controller = DmpcController.from_scenario(scenario)
    assert type(controller.strategy).__name__ == kind and controller.plant.law.curve is controller.law.curve
    theta = controller.step(compose(scenario).initial_positions)
    assert theta.shape == (12, 2) and np.all(np.abs(theta) <= scenario.mpc.theta_max)


def test_a_fourth_strategy_drops_in():
    """A strategy of its own (every robot circulates at the bound, no convergence term), registered
    under a new mode: the scenario accepts the mode, the estimate takes its footprint, the
    simulator runs it, and the three built-in strategies are untouched."""

    @register("circulate")
    class Circulate(ThetaStrategy):
        def __init__(self, count, comm_range, theta_max):
            self.rows, self.comm_range, self.theta_max = count, comm_range, theta_max

        @classmethod
        def from_blocks(cls, blocks, backend, links):
            return cls(blocks.count, blocks.comm_range, blocks.ocp.theta_max)

        @classmethod
        def footprint(cls, count, steps, neighbours, solver, admm_iterations):
            return Footprint(solves_per_cycle=0, problem_bytes=0.0, build_seconds=0.0)

        def initial_theta(self):
            return np.tile([0.0, self.theta_max], (self.rows, 1))

        def step(self, cycle, measured, theta, should_stop=None):
            return StrategyStep(self.initial_theta(), neighbour_counts(measured, self.comm_range)[2])

    try:
        scenario = load_scenario(SMALL, ['mpc.mode="circulate"', "duration=1.0"])
        result = ct.run(scenario)
        assert np.all(result.arrays["theta"] == [0.0, 1.0]) and result.metrics.mode == "circulate"
        assert result.metrics.solves == 0
    finally:
        del STRATEGIES["circulate"]
    assert list(STRATEGIES) == ["distributed", "centralized", "none"]


def test_one_composition_feeds_the_controller_and_the_world():
    scenario = load_scenario(SMALL, ['robots.dynamics="double"', 'safety.filter="cbf"', "network.loss=0.1",
                                     "mpc.eps_e=0.5", "mpc.max_neighbours=3"])
    blocks = compose(scenario)
    assert blocks.plant.state_dim == 4 and blocks.ocp.avoidance.eps_e == 0.5 and blocks.max_neighbours == 3
    assert blocks.safety is not None and blocks.network.loss == 0.1 and blocks.count == 12
    controller = DmpcController.from_blocks(blocks)
    assert controller.safety is blocks.safety and controller.network is not None
    assert controller.strategy.max_neighbours == 3
    # eps_e's default, 4 r^2, made in one place
    assert compose(load_scenario(SMALL, ["robots.radius=0.25"])).ocp.avoidance.eps_e == pytest.approx(0.25)


def test_mode_none_applies_the_baseline_theta_from_the_start():
    scenario = load_scenario(SMALL, ['mpc.mode="none"', "baseline.theta=[0.2, 0.3]"])
    controller = DmpcController.from_scenario(scenario)
    np.testing.assert_array_equal(controller.theta, np.tile([0.2, 0.3], (12, 1)))


def test_the_neighbour_search_is_loaded_when_the_controller_is_built(loaded_by):
    """Every cycle pairs the robots with SciPy's k-d tree: imported when the controller is built
    (its build time), not in the first cycle (whose time is the cycle's and the run's: a third of
    a second had been the first cycle of a 20-robot run)."""
    setup = ("from curvetrack.dmpc import DmpcController\n"
             "from curvetrack.scenario import load_scenario\n"
             f"scenario = load_scenario({SMALL!r}, ['duration=0.2'])")
    assert loaded_by(setup, "DmpcController.from_scenario(scenario)", "scipy.spatial") == (False, True)
