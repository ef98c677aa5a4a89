"""The OCPs and the Ipopt backend, checked against a second solver and against the ADMM theory."""

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import minimize

from curvetrack.admm.agent import (
    fuse,
    neighbourhood,
    propose,
    start_cycle,
    update_duals,
)
from curvetrack.curves import named_curve
from curvetrack.dynamics import make_dynamics
from curvetrack.fields import ParameterizedFieldLaw
from curvetrack.mpc import (
    AvoidanceSettings,
    IpoptBackend,
    OcpSettings,
    build_central_problem,
    build_local_problem,
)
from curvetrack.mpc.costs import exponential_repulsion, set_repulsion
from curvetrack.mpc.solution import BatchSolution


def _dynamics(kind):
    return make_dynamics(kind, ParameterizedFieldLaw(named_curve("quartic-small")))


def test_repulsion_terms():
    # (4.23) with eps_e = (2r)^2 is 1 at contact; (5.9) scales it by exp(-2 zeta eps_e).
    r, zeta = 0.3, 10.0
    assert exponential_repulsion((2 * r) ** 2, zeta, 4 * r**2, "4.23") == pytest.approx(1.0)
    assert float(exponential_repulsion((2 * r) ** 2, zeta, 4 * r**2, "5.9")) == pytest.approx(np.exp(-2 * zeta * 4 * r**2))
    assert float(set_repulsion(0.8**2 + 1e-9, 0.6, 0.2)) == pytest.approx(0.0, abs=1e-12)
    assert float(set_repulsion(0.5**2, 0.6, 0.2)) == pytest.approx((0.8**2 - 0.25) ** 2)


def test_local_problem_cost_by_hand():
    """Evaluate (4.9) with (4.23) for one robot and one neighbour against a NumPy rollout."""
    dynamics = _dynamics("single")
    settings = OcpSettings(horizon=0.5)
    problem = build_local_problem(dynamics, settings, 1)
    x0 = np.array([1.2, 0.1, 1.5, -0.2])
    y, z = np.array([0.1, -0.2, 0.3, 0.05]), np.array([0.4, 0.2, -0.1, 0.3])
    theta = np.array([0.3, 0.6, -0.4, 0.9])
    law = dynamics.law
    paths = []
    for s in range(2):
        p = x0[2 * s : 2 * s + 2].copy()
        path = [p.copy()]
        for _ in range(5):
            p = p + 0.1 * law.velocity(p[None], theta[2 * s : 2 * s + 2][None])[0]
            path.append(p.copy())
        paths.append(np.array(path))
    d2 = np.sum((paths[0] - paths[1]) ** 2, axis=1)[:5]  # left rule: steps 0..K-1
    expected = 0.5 * (1.0 * (0.3 - 0.5) ** 2 + 2.0 * (0.6 - 0.5) ** 2)
    expected += 50.0 * np.sum(0.1 * np.exp(-10.0 * (d2 - 0.36)))
    expected += y @ (theta - z) + 4.0 / 2 * np.sum((theta - z) ** 2)
    value = float(problem.cost_function()(theta, np.concatenate([x0, y, z])))
    assert value == pytest.approx(expected, rel=1e-10)


@pytest.mark.parametrize("kind", ["single", "double"])
@pytest.mark.parametrize("scheme", ["exponential", "set"])
def test_ipopt_matches_a_second_solver(kind, scheme):
    """Ipopt's optimum of local problems equals SciPy L-BFGS-B's (exact gradients) to 1e-6."""
    dynamics = _dynamics(kind)
    settings = OcpSettings(avoidance=AvoidanceSettings(scheme=scheme))
    problem = build_local_problem(dynamics, settings, 2)
    backend = IpoptBackend()
    f = problem.cost_function()
    grad = ca.Function("g", [problem.theta, problem.param], [ca.gradient(problem.cost, problem.theta)])
    rng = np.random.default_rng(5)
    d = dynamics.state_dim
    for _ in range(4):
        positions = np.array([1.4, 0.0]) + rng.normal(0, 0.3, size=(3, 2))
        x0 = np.zeros((3, d))
        x0[:, :2] = positions
        params = np.concatenate([x0.ravel(), rng.normal(0, 0.2, 6), rng.uniform(-0.5, 0.5, 6)])
        result = backend.solve(problem, params[None], np.zeros((1, 6)))
        assert result.success[0], result.status
        assert np.all(result.theta <= 1.0) and np.all(result.theta >= -1.0)
        best = np.inf
        for start in (np.zeros(6), result.theta[0], rng.uniform(-1, 1, 6)):
            ref = minimize(lambda t: float(f(t, params)), start, jac=lambda t: np.asarray(grad(t, params)).ravel(),
                           method="L-BFGS-B", bounds=[(-1, 1)] * 6, options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 5000})
            best = min(best, ref.fun)
        assert result.cost[0] <= best + 1e-6 * max(1.0, abs(best))


def test_distributed_admm_agrees_with_centralized():
    """With many ADMM iterations, Algorithm 4.1 reaches the centralized optimum of (5.8)."""
    dynamics = _dynamics("single")
    settings = OcpSettings(horizon=0.5, rho=4.0)
    positions = np.array([[1.35, 0.0], [1.45, 0.55], [1.0, -0.6]])
    backend = IpoptBackend()
    central = build_central_problem(dynamics, settings, 3)
    nb = neighbourhood(positions, 1.5)
    assert list(nb.counts) == [2, 2, 2]
    mask = np.ones(3)
    reference = backend.solve(central, np.concatenate([positions.ravel(), mask])[None], np.zeros((1, 6)))
    assert reference.success[0]
    agents = start_cycle(nb.slots, nb.gather(positions), nb.gather(np.zeros((3, 2))), settings.rho)
    problems = {}

    def problem_for(n):
        return problems.setdefault(n, build_local_problem(dynamics, settings, n))

    for _ in range(300):
        agents, theta, y, report = propose(agents, problem_for, backend)
        assert report.success.all()
        z = fuse(agents, nb.route(theta), nb.route(y))
        agents = update_duals(agents, nb.gather(z))
    np.testing.assert_allclose(z, reference.theta[0].reshape(3, 2), atol=2e-4)
    np.testing.assert_allclose(agents.theta[:, 0], reference.theta[0].reshape(3, 2), atol=2e-4)
    # consensus: every copy of theta_j agrees with z_j
    copies = agents.theta[nb.mask]
    np.testing.assert_allclose(copies, z[nb.slots[nb.mask]], atol=2e-4)


class FailingBackend:
    """Fails every solve and returns garbage: nothing of it may reach the robots."""

    name = "failing"

    def solve(self, problem, params, theta0):
        count = params.shape[0]
        return BatchSolution(np.full((count, problem.n_theta), np.nan), np.full(count, np.nan),
                             np.zeros(count, dtype=bool), ("Invalid_Number_Detected",) * count, np.zeros(count))


def test_failed_solves_keep_the_last_good_theta():
    from curvetrack.dmpc import DmpcBlocks, DmpcLoop
    from curvetrack.sim.dmpc import simulate_dmpc

    for mode in ("distributed", "centralized"):
        config = DmpcBlocks(plant=_dynamics("single"), initial_positions=np.array([[1.0, 0.0], [1.5, 0.4]]),
                            duration=0.3, loop=DmpcLoop(mode=mode))
        trace = simulate_dmpc(config, FailingBackend())
        assert np.all(np.isfinite(trace.position))
        np.testing.assert_allclose(trace.theta, 0.5)  # the initial theta_d, never replaced
        assert trace.fallbacks == 2 * 3
        assert not trace.solve_success.any() and len(trace.solve_success) > 0


def test_pair_mask_follows_pair_index_order():
    from curvetrack.mpc.problem import pair_index, pair_mask

    rows, cols = pair_index(7)
    rng = np.random.default_rng(0)
    chosen = rng.random(len(rows)) < 0.4
    mask = pair_mask(7, rows[chosen], cols[chosen])
    np.testing.assert_array_equal(mask, chosen.astype(float))
    assert pair_mask(7, [], []).sum() == 0


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@given(st.integers(1, 40), st.floats(0.3, 3.0), st.integers(0, 10_000))
@settings(max_examples=60, deadline=None)
def test_neighbourhood_routing_over_random_layouts(count, comm_range, seed):
    positions = np.random.default_rng(seed).uniform(-3, 3, size=(count, 2))
    nb = neighbourhood(positions, comm_range)
    distance = np.linalg.norm(positions[:, None] - positions[None], axis=-1)
    for i in range(count):
        expected = sorted(j for j in range(count) if j != i and distance[i, j] <= comm_range)
        assert list(nb.slots[i, 1 : 1 + nb.counts[i]]) == expected
        assert nb.slots[i, 0] == i and np.all(nb.slots[i, 1 + nb.counts[i] :] == -1)
    # a message i writes about j arrives at j, in the slot where j keeps i
    outgoing = np.zeros(nb.slots.shape + (2,))
    rows, cols = np.nonzero(nb.mask)
    outgoing[rows, cols, 0], outgoing[rows, cols, 1] = rows, nb.slots[rows, cols]
    incoming = nb.route(outgoing)
    np.testing.assert_array_equal(incoming[rows, cols, 0], nb.slots[rows, cols])  # sender
    np.testing.assert_array_equal(incoming[rows, cols, 1], rows)  # about the receiver itself
    gathered = nb.gather(positions)
    np.testing.assert_array_equal(gathered[rows, cols], positions[nb.slots[rows, cols]])
