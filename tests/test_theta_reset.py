"""Why the DMPC was slow to the curve (docs/explanation/dmpc-speed.md), against the closed form:
with ``admm_reset = "zero"`` an isolated robot's ADMM is theta = (2 eta H theta_d + rho z) /
(2 eta H + rho), z = theta, from z = 0, so after n iterations it applies theta_d (1 - r^n), r =
rho / (2 eta H + rho), never theta_d; with ``"previous"`` it applies theta_d."""

import numpy as np
import pytest

from curvetrack.experiments.runner import run_scenario
from curvetrack.scenario.load import load_scenario

ALONE = ["robots.count=1", "duration=0.3"]


@pytest.mark.parametrize("solver", ["fast", "ipopt"])
@pytest.mark.parametrize("iterations, rho, horizon", [(5, 4.0, 1.0), (3, 1.0, 0.5), (12, 8.0, 2.0)])
def test_an_isolated_robot_applies_the_closed_form_theta(solver, iterations, rho, horizon):
    settings = load_scenario("dmpc-baseline", [*ALONE, f'mpc.solver="{solver}"', f"mpc.admm_iterations={iterations}",
                                               f"mpc.rho={rho}", f"mpc.horizon={horizon}"])
    mpc = settings.mpc
    expected = [td * (1 - (rho / (2 * eta * horizon + rho)) ** iterations)
                for td, eta in zip(mpc.theta_d, (mpc.eta1, mpc.eta2))]
    theta = run_scenario(settings).arrays["theta"][:, 0]
    assert np.allclose(theta, expected, atol=1e-6), (theta, expected)


def test_with_the_previous_reset_an_isolated_robot_applies_theta_d():
    settings = load_scenario("dmpc-baseline", [*ALONE, 'mpc.admm_reset="previous"'])
    theta = run_scenario(settings).arrays["theta"][:, 0]
    assert np.allclose(theta, settings.mpc.theta_d, atol=1e-6)
