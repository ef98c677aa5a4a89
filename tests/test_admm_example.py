"""The ADMM example of Sec. 2.6.1 reaches the true optimum of (2.35); its x-updates are exact."""

import numpy as np
import pytest

from curvetrack.admm.example import TRUE_OPTIMUM, run_admm_example


def closed_form_admm(rho, iterations):
    """A second implementation: each x-update (2.37) is a 2x2 linear solve."""
    targets = [(0, 1.0), (1, 3.0), (0, 6.0)]
    x, y, z = np.zeros((3, 2)), np.zeros((3, 2)), np.zeros(2)
    for _ in range(iterations):
        for i, (c, target) in enumerate(targets):
            # grad: 2 e_c (x_c - target) + (2/3) [1, -1] (x_0 - x_1) + y + rho (x - z) = 0
            a = (2 / 3) * np.array([[1.0, -1.0], [-1.0, 1.0]]) + rho * np.eye(2)
            a[c, c] += 2.0
            b = rho * z - y[i]
            b[c] += 2.0 * target
            x[i] = np.linalg.solve(a, b)
        z = np.mean(x + y / rho, axis=0)
        y = y + rho * (x - z)
    return x, y, z


def test_true_optimum():
    # grad f = 0 for f = (c1-1)^2 + (c2-3)^2 + (c1-6)^2 + (c1-c2)^2
    c1, c2 = TRUE_OPTIMUM
    assert 2 * (c1 - 1) + 2 * (c1 - 6) + 2 * (c1 - c2) == pytest.approx(0)
    assert 2 * (c2 - 3) - 2 * (c1 - c2) == pytest.approx(0)


@pytest.mark.parametrize("rho, iterations", [(1.0, 20), (5.0, 40)])
def test_matches_closed_form_iterates(rho, iterations):
    result = run_admm_example(rho, iterations)
    x, y, z = closed_form_admm(rho, iterations)
    np.testing.assert_allclose(result.x[-1], x, atol=1e-6)
    np.testing.assert_allclose(result.y[-1], y, atol=1e-6)
    np.testing.assert_allclose(result.z[-1], z, atol=1e-6)


def test_reaches_the_optimum():
    assert np.linalg.norm(run_admm_example(1.0, 20).z[-1] - TRUE_OPTIMUM) < 2e-3
    long_run = run_admm_example(1.0, 200)
    np.testing.assert_allclose(long_run.z[-1], TRUE_OPTIMUM, atol=1e-6)
    np.testing.assert_allclose(long_run.x[-1], np.tile(TRUE_OPTIMUM, (3, 1)), atol=1e-6)
    # multipliers sum to zero at consensus (optimality of the global problem)
    np.testing.assert_allclose(long_run.y[-1].sum(axis=0), 0.0, atol=1e-6)
