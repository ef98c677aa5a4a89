"""The fast OCP backend, held to second implementations: CasADi's own cost, gradient and Hessian
of the same problems, and Ipopt's optima. (The cascade's engines: test_engines.py.)"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from curvetrack.admm.agent import AgentBatch, propose
from curvetrack.curves.library import NAMED_CURVES
from curvetrack.curves.planar import curve_from_expression
from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.planar import make_dynamics
from curvetrack.studies.bench import RecordingBackend
from curvetrack.experiments.cascade import build_cascade_config
from curvetrack.dmpc import compose
from curvetrack.fields.planar import ParameterizedFieldLaw
from curvetrack.mpc.backends import IpoptBackend, make_backend
from curvetrack.mpc.costs import AvoidanceSettings
from curvetrack.mpc.fast import FastBackend
from curvetrack.mpc.problem import (
    OcpSettings,
    build_central_problem,
    build_local_problem,
)
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.cascade import simulate_cascade
from curvetrack.sim.dmpc import simulate_dmpc

LAW = ParameterizedFieldLaw(curve_from_expression(NAMED_CURVES["quartic-small"]))
FAST = FastBackend()


def _settings(scheme="exponential", quadrature="left", form="4.23") -> OcpSettings:
    return OcpSettings(avoidance=AvoidanceSettings(scheme=scheme, exponential_form=form), quadrature=quadrature)


def _local_instances(rng, dynamics, n, count):
    m, d = n + 1, dynamics.state_dim
    x0 = np.zeros((count, m, d))
    x0[:, :, :2] = rng.uniform(-1.5, 1.5, (count, 1, 2)) + rng.normal(0, 0.5, (count, m, 2))
    if d == 4:
        x0[:, :, 2:] = rng.normal(0, 0.3, (count, m, 2))
    y, z = rng.normal(0, 0.5, (count, 2 * m)), rng.uniform(-1, 1, (count, 2 * m))
    return np.concatenate([x0.reshape(count, -1), y, z], axis=1), rng.uniform(-1, 1, (count, 2 * m))


def _casadi_derivatives(problem, params, theta):
    hessian, gradient = ca.hessian(problem.cost, problem.theta)
    function = ca.Function("fgh", [problem.theta, problem.param], [problem.cost, gradient, hessian])
    out = [function(t, p) for t, p in zip(theta, params)]
    return (np.array([float(o[0]) for o in out]), np.array([np.asarray(o[1]).ravel() for o in out]),
            np.array([np.asarray(o[2]) for o in out]))


@pytest.mark.parametrize("dynamics_kind", ["single", "double"])
@pytest.mark.parametrize("scheme,quadrature,form", [("exponential", "left", "4.23"), ("set", "left", "4.23"),
                                                    ("exponential", "right", "5.9"), ("set", "right", "4.23")])
def test_driver_cost_gradient_hessian_equal_casadi(dynamics_kind, scheme, quadrature, form):
    rng = np.random.default_rng(3)
    dynamics = make_dynamics(dynamics_kind, LAW)
    for n in (0, 1, 3):
        problem = build_local_problem(dynamics, _settings(scheme, quadrature, form), n)
        params, theta = _local_instances(rng, dynamics, n, 6)
        cost, grad, hess = FAST.evaluate(problem, params, theta)
        ref_cost, ref_grad, ref_hess = _casadi_derivatives(problem, params, theta)
        scale = 1 + np.abs(ref_hess).max()
        np.testing.assert_allclose(cost, ref_cost, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(grad, ref_grad, rtol=1e-10, atol=1e-10 * scale)
        np.testing.assert_allclose(hess, ref_hess, rtol=1e-8, atol=1e-8 * scale)


def test_central_problem_matches_casadi_and_ipopt():
    rng = np.random.default_rng(4)
    dynamics = make_dynamics("single", LAW)
    problem = build_central_problem(dynamics, _settings(), 4)
    grid = np.array([[0.0, 0.0], [0.9, 0.0], [0.0, 0.9], [0.9, 0.9]]) + np.array([1.0, 0.5])  # 0.9 m apart
    positions = grid + rng.normal(0, 0.1, (3, 4, 2))
    masks = rng.integers(0, 2, (3, 6)).astype(float)
    params = np.concatenate([positions.reshape(3, -1), masks], axis=1)
    theta = rng.uniform(-1, 1, (3, 8))
    cost, grad, _ = FAST.evaluate(problem, params, theta)
    ref_cost, ref_grad, _ = _casadi_derivatives(problem, params, theta)
    np.testing.assert_allclose(cost, ref_cost, rtol=1e-12)
    np.testing.assert_allclose(grad, ref_grad, atol=1e-9)
    fast, ipopt = FAST.solve(problem, params, theta), IpoptBackend().solve(problem, params, theta)
    assert fast.success.all() and ipopt.success.all()
    np.testing.assert_allclose(fast.cost, ipopt.cost, rtol=1e-7)


@pytest.fixture(scope="module")
def recorded():
    """Local problems as a real run hands them to the backend: 1 s, 12 robots, each combination."""
    out = {}
    for dynamics in ("single", "double"):
        for scheme in ("exponential", "set"):
            scenario = load_scenario("scenarios/dmpc-distributed-small.toml", [
                "duration=1.0", f'robots.dynamics="{dynamics}"', f'mpc.avoidance="{scheme}"', 'mpc.solver="fast"'])
            recorder = RecordingBackend(FastBackend())
            simulate_dmpc(compose(scenario), recorder)
            out[dynamics, scheme] = recorder.calls
    return out


@pytest.mark.parametrize("key", [("single", "exponential"), ("single", "set"), ("double", "exponential"),
                                 ("double", "set")])
def test_same_optimum_as_ipopt_on_recorded_problems(recorded, key):
    """Relative cost gap <= 1e-6 on every recorded problem where Ipopt converged; bounds exact."""
    ipopt = IpoptBackend()
    checked = 0
    for call in recorded[key][::4]:  # every 4th ADMM iteration keeps the test short
        for (problem, params, theta0), fast in zip(call, FAST.solve_groups(call)):
            reference = ipopt.solve(problem, params, theta0)
            assert fast.success.all(), set(fast.status)
            assert np.all(fast.theta >= problem.lb) and np.all(fast.theta <= problem.ub)
            cost = problem.cost_function().map(len(params))
            f_fast = np.asarray(cost(fast.theta.T, params.T)).ravel()
            f_ipopt = np.asarray(cost(reference.theta.T, params.T)).ravel()
            np.testing.assert_allclose(fast.cost, f_fast, rtol=1e-12, atol=1e-12)  # reported = true cost
            gap = (f_fast - f_ipopt) / np.maximum(np.abs(f_ipopt), 1e-9)
            assert np.all(gap[reference.success] <= 1e-6), gap.max()
            checked += int(reference.success.sum())
    assert checked >= 50


def test_groups_in_one_call_equal_separate_calls(recorded):
    call = max(recorded["single", "exponential"], key=len)
    assert len(call) >= 2  # several neighbour counts in one ADMM iteration
    together = FAST.solve_groups(call)
    for (problem, params, theta0), joint in zip(call, together):
        alone = FAST.solve(problem, params, theta0)
        np.testing.assert_array_equal(joint.theta, alone.theta)
        assert joint.batched and joint.iterations is not None


def test_bounds_active_and_converged():
    """A strong pull outside the box: the solution sits on the bound, the status says converged."""
    dynamics = make_dynamics("single", LAW)
    problem = build_local_problem(dynamics, _settings(), 0)
    params = np.array([[3.0, 0.0, -20.0, 0.0, 5.0, 0.0]])  # y0 = -20 pushes theta_1 up
    out = FAST.solve(problem, params, np.zeros((1, 2)))
    assert out.success[0] and out.status[0] == "converged"
    assert out.theta[0, 0] == problem.ub[0]
    reference = IpoptBackend().solve(problem, params, np.zeros((1, 2)))
    np.testing.assert_allclose(out.theta, reference.theta, atol=1e-7)


def test_non_finite_input_fails_clearly_and_is_not_applied():
    dynamics = make_dynamics("single", LAW)
    problem = build_local_problem(dynamics, _settings(), 1)
    params, theta0 = _local_instances(np.random.default_rng(0), dynamics, 1, 2)
    params[1, 0] = np.nan
    out = FAST.solve(problem, params, theta0)
    assert out.success.tolist() == [True, False]
    assert out.status[1].startswith("non_finite")
    # In an ADMM step the failed agent keeps its warm start.
    slots = np.array([[0, 1], [1, 0]])
    x0 = params[:, :4].reshape(2, 2, 2)
    agents = AgentBatch(slots=slots, x0=x0, theta=theta0.reshape(2, 2, 2), y=np.zeros((2, 2, 2)),
                        z=np.zeros((2, 2, 2)), rho=4.0)
    new, _, _, report = propose(agents, lambda n: build_local_problem(dynamics, _settings(), n), FAST)
    assert report.success.tolist() == [True, False]
    np.testing.assert_array_equal(new.theta[1], agents.theta[1])
    assert np.all(np.isfinite(new.theta))


def test_make_backend_and_fast_scenario_metrics(tmp_path):
    assert make_backend("fast").name == "fast"
    scenario = load_scenario("scenarios/dmpc-distributed-small.toml", ["duration=1.0", 'mpc.solver="fast"'])
    config = compose(scenario)
    fast = simulate_dmpc(config, FastBackend())
    ipopt = simulate_dmpc(config, IpoptBackend())
    assert fast.solve_batched and not ipopt.solve_batched
    assert fast.fallbacks == 0 and not fast.collision_pairs
    np.testing.assert_allclose(fast.position, ipopt.position, atol=1e-5)  # same optima, same closed loop


def test_plant_trajectory_equals_repeated_steps():
    dynamics = make_dynamics("double", LAW)
    states = np.random.default_rng(1).normal(size=(5, 4))
    theta = np.random.default_rng(2).uniform(-1, 1, (5, 2))
    steps = dynamics.trajectory(states, theta, 0.1, 10, "rk4")
    state = states
    for k in range(10):
        state = dynamics.step(state, theta, 0.01, 1, "rk4")
        np.testing.assert_allclose(steps[k], state, atol=1e-14)


DISTURBANCE = ForceDisturbance([ForcePulse("x", "sin", 4.0, 1.0, 0.0, 1.0), ForcePulse("z", "constant", 2.0, 0.0, 0.0, 0.3)])


def test_disturbance_at_equals_calls():
    times = np.linspace(-0.1, 1.2, 57)
    np.testing.assert_array_equal(DISTURBANCE.at(times), np.array([DISTURBANCE(t) for t in times]))


def test_bench_quick_json(tmp_path):
    """`curvetrack bench --quick --json`: the report's shape (the figures of a smoke run mean nothing)."""
    import json

    from typer.testing import CliRunner

    from curvetrack.cli import app

    result = CliRunner().invoke(app, ["bench", "--quick", "--json", "--out", str(tmp_path / "bench.json")])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report == json.loads((tmp_path / "bench.json").read_text())
    for case in report["solvers"].values():
        assert case["problems"] > 0 and case["fast"]["batched"]
        assert case["ipopt"]["median_ms"] > 0 and case["fast"]["median_ms"] > 0
        assert case["max_rel_cost_gap"] <= 1e-6 and case["max_bound_violation"] <= 0
    assert set(report["quadrotors"]) == {"1", "2"} and set(report["dmpc_cycle"]) == {"12", "24"}
    assert all(q["real_time_factor"] > 0 for q in report["quadrotors"].values())


def test_without_a_compiler_fast_is_refused_in_one_line_and_the_cascade_falls_back(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from curvetrack.cli import app

    monkeypatch.setenv("CC", "no-such-compiler")
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    monkeypatch.setenv("CURVETRACK_CACHE", str(tmp_path / "cache"))  # nothing compiled yet
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["run", "scenarios/dmpc-distributed-small.toml", "--set", 'mpc.solver="fast"',
                                      "--set", "duration=0.2", "--out", str(out), "--no-plots"])
    assert result.exit_code == 2
    assert "C compiler" in result.output and not out.exists()
    config = build_cascade_config(load_scenario("scenarios/quad-4.toml", ["duration=0.2"]))
    with pytest.warns(RuntimeWarning, match="mapped"):
        trace = simulate_cascade(config)
    assert len(trace.t) == 21 and np.all(np.isfinite(trace.position))


def test_shared_reciprocals_equal_the_divisions_they_replace():
    from curvetrack.codegen import shared_reciprocals

    x, y = ca.SX.sym("x", 3), ca.SX.sym("y")
    norm = ca.sqrt(ca.sumsqr(x) + y**2)
    original = ca.Function("f", [x, y], [ca.vertcat(x / norm, (x[0] * x[1]) / norm, ca.sin(x[2]) / y, x[1] / (y + 1))])
    shared = shared_reciprocals(original)
    divisions = [shared.instruction_input(k)[1] for k in range(shared.n_instructions())
                 if shared.instruction_id(k) == ca.OP_DIV]
    assert len(divisions) == len(set(divisions))  # no denominator divides twice
    assert sum(original.instruction_id(k) == ca.OP_DIV for k in range(original.n_instructions())) == 6
    rng = np.random.default_rng(5)
    for _ in range(200):
        args = rng.normal(0, 10, 3), rng.normal(0, 10)
        a, b = np.asarray(original(*args)).ravel(), np.asarray(shared(*args)).ravel()
        np.testing.assert_allclose(b, a, rtol=4e-16 * 4, atol=0)
    # a zero or NaN denominator gives what the division gave
    for args in ((np.zeros(3), 0.0), (np.array([np.nan, 1.0, 1.0]), 1.0), (np.ones(3), np.nan)):
        a, b = np.asarray(original(*args)).ravel(), np.asarray(shared(*args)).ravel()
        np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
        np.testing.assert_array_equal(a[~np.isnan(a)], b[~np.isnan(b)])


def test_far_from_the_origin_newton_converges_in_a_few_iterations():
    """Robots 300-500 m from the origin round their pair distances to ~1e-13 m: a full Newton step
    shorter than step_tol is taken without a line search that cannot see its decrease (the
    100,000-robot bench had 1.6 % of its solves run to max_iter before)."""
    from curvetrack.curves.library import quartic

    scale = 91.0
    law = ParameterizedFieldLaw(curve_from_expression(quartic(0.5 / scale**4, -0.6 / scale**4, 0.3 / scale**4)))
    dynamics = make_dynamics("single", law)
    rng = np.random.default_rng(11)
    for n in (1, 2, 3):
        problem = build_local_problem(dynamics, OcpSettings(), n)
        count, m = 300, n + 1
        centre = rng.uniform(250, 500, (count, 1, 2)) * rng.choice([-1, 1], (count, 1, 2))
        x0 = centre + rng.normal(0, 0.7, (count, m, 2))
        theta0 = np.clip(rng.normal(0.3, 0.2, (count, 2 * m)), -1, 1)
        params = np.concatenate([x0.reshape(count, -1), rng.normal(0, 0.3, (count, 2 * m)),
                                 np.clip(rng.normal(0.3, 0.2, (count, 2 * m)), -1, 1)], axis=1)
        solution = FAST.solve(problem, params, theta0)
        assert solution.success.all(), [s for s in solution.status if s != "converged"][:3]
        assert solution.iterations.max() <= 50  # (max_iter is 100)
