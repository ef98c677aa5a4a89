"""The safety filter (curvetrack.safety): its QPs against a second solver (ProxQP), its output
against every constraint it was given over random configurations, a head-on case that collides
without it and not with it, and its keys in a scenario."""

from __future__ import annotations

import json

import numpy as np
import pytest

from curvetrack.curves.planar import curve_from_expression
from curvetrack.dynamics.planar import make_dynamics
from curvetrack.fields.planar import ParameterizedFieldLaw
from curvetrack.safety import SafetyFilter, SafetySettings, default_bounds
from curvetrack.dmpc import DmpcBlocks
from curvetrack.sim.dmpc import DmpcWorld

SMALL = "scenarios/dmpc-distributed-small.toml"
CASES = [("velocity", "braking"), ("acceleration", "braking"), ("acceleration", "second-order"),
         ("acceleration", "stopping")]


def make(command="velocity", barrier="braking", solver="exact", bound=1.5, dim=2, **changes):
    settings = SafetySettings(filter="cbf", barrier=barrier, solver=solver, **changes)
    return SafetyFilter(settings, radius=0.3, comm_range=1.5, bound=bound, command=command, dim=dim)


def crowd(rng, n, dim=2, spread=1.0):
    side = spread * n ** (1 / dim)
    return (rng.uniform(0, side, (n, dim)), rng.normal(0, 0.7, (n, dim)), rng.uniform(-2.0, 2.0, (n, dim)))


@pytest.mark.parametrize("command, barrier", CASES)
def test_the_output_satisfies_every_constraint_it_was_given(command, barrier):
    """Over random crowds: every robot the filter did not declare infeasible meets each of its
    neighbour constraints (the reference's rows: the same CasADi function) and its bounds."""
    rng = np.random.default_rng(1)
    fil = make(command, barrier)
    checked = 0
    for _ in range(40):
        p, v, u = crowd(rng, 25)
        out = fil(p, u, v, step=0.01)
        src, _, a, b = fil.constraints(p, v, step=0.01)
        ok = out.status[src] < 2
        if barrier == "stopping":  # scaled towards braking: where braking itself misses a row (h < 0, closing
            # faster than a sub-step can undo) the command keeps only braking's displacement (test below)
            misses = np.einsum("ij,ij->i", a, fil.brake(v, 0.01)[src]) > b + 1e-9 * (1 + np.abs(b))
            ok &= ~np.isin(src, src[misses])
        lhs = np.einsum("ij,ij->i", a[ok], out.command[src[ok]])
        assert np.all(lhs <= b[ok] + 1e-7 * (1 + np.abs(b[ok])))
        solved = out.status < 2
        assert np.all(np.abs(out.command[solved]) <= fil.bound * (1 + 1e-9))
        checked += int(ok.sum())
    # random crowds put many robots inside a neighbour's stopping gap (h < 0): fewer robots are left to check
    assert checked > (400 if barrier == "stopping" else 1000)


@pytest.mark.parametrize("command, barrier", CASES)
def test_the_exact_solver_agrees_with_proxqp(command, barrier):
    """The compiled active-set solver and ProxQP (proxsuite) on the same QPs: the same
    commands to 1e-7 where both solve, the same neighbour counts, the same robots changed."""
    rng = np.random.default_rng(2)
    exact, reference = make(command, barrier), make(command, barrier, solver="proxsuite")
    changed = 0
    for _ in range(30):
        p, v, u = crowd(rng, 30)
        a, b = exact(p, u, v, step=0.01), reference(p, u, v, step=0.01)
        assert np.array_equal(a.counts, b.counts)
        both = (a.status < 2) & (b.status < 2)
        assert np.allclose(a.command[both], b.command[both], atol=1e-7)
        for i in np.nonzero((a.status >= 2) != (b.status >= 2))[0]:  # ProxQP can stop short on a sliver
            assert (a.status[i] < 2) == feasible(exact, p, v, i), i
        changed += a.interventions
    assert changed > 100


def feasible(fil, p, v, i) -> bool:
    """Does robot i's QP have a feasible point (a linear program, scipy's HiGHS)?"""
    from scipy.optimize import linprog

    src, _, a, b = fil.constraints(p, v)
    dim = p.shape[1]
    matrix = np.concatenate([a[src == i], np.eye(dim), -np.eye(dim)])
    upper = np.concatenate([b[src == i], np.full(2 * dim, fil.bound)])
    return linprog(np.zeros(dim), A_ub=matrix, b_ub=upper, bounds=[(None, None)] * dim).status == 0


def test_a_command_that_meets_its_constraints_is_left_exactly_as_it_is():
    rng = np.random.default_rng(3)
    fil = make()
    p = rng.uniform(0, 100, (200, 2))  # sparse: few neighbours
    u = rng.uniform(-1, 1, (200, 2))
    out = fil(p, u)
    src, _, a, b = fil.constraints(p, np.zeros_like(p))
    active = np.zeros(200, dtype=bool)
    np.logical_or.at(active, src, np.einsum("ij,ij->i", a, u[src]) > b)
    assert (~active).sum() > 150
    assert np.array_equal(out.command[~active], u[~active]) and np.all(out.status[~active] == 0)
    alone = make()(np.array([[0.0, 0.0], [10.0, 0.0]]), np.array([[1.0, -1.0], [0.3, 0.2]]))
    assert np.array_equal(alone.command, [[1.0, -1.0], [0.3, 0.2]]) and alone.interventions == 0


def test_an_infeasible_robot_brakes_at_the_bound_and_is_counted():
    """A robot already inside the distance of two neighbours on either side cannot move away from
    both: it stops (single integrators), or brakes without reversing within the step (double)."""
    p = np.array([[0.0, 0.0], [-0.5, 0.0], [0.5, 0.0]])
    out = make()(p, np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]))
    assert not feasible(make(), p, np.zeros_like(p), 0)
    assert out.status[0] == 2 and np.array_equal(out.command[0], [0.0, 0.0]) and out.infeasible >= 1
    v = np.array([[0.5, 0.0], [0.0, 0.0], [0.0, 0.0]])
    double = make("acceleration", bound=2.0)(p, np.array([[3.0, 0.0], [0.0, 0.0], [0.0, 0.0]]), v, step=0.01)
    assert double.status[0] == 2 and np.allclose(double.command[0], [-2.0, 0.0])
    nan = make()(np.array([[np.nan, 0.0], [5.0, 0.0]]), np.array([[1.0, 0.0], [1.0, 0.0]]))
    assert nan.status[0] == 3 and np.array_equal(nan.command[0], [0.0, 0.0]) and nan.status[1] == 0


def test_three_dimensions_work_through_the_same_code():
    rng = np.random.default_rng(4)
    exact, reference = make(dim=3), make(dim=3, solver="proxsuite")
    p, v, u = crowd(rng, 40, dim=3, spread=0.8)
    a, b = exact(p, u), reference(p, u)
    both = (a.status < 2) & (b.status < 2)
    assert a.interventions > 5 and np.allclose(a.command[both], b.command[both], atol=1e-7)


def head_on(dynamics: str, safety) -> DmpcWorld:
    """Two robots on the unit circle's opposite sides, circulating towards each other (theta
    held, no MPC), for 3 s."""
    law = ParameterizedFieldLaw(curve_from_expression("x**2 + y**2 - 1"))
    plant = make_dynamics(dynamics, law)
    config = DmpcBlocks(plant=plant, initial_positions=np.array([[1.0, 0.0], [-1.0, 0.0]]), duration=3.0,
                        radius=0.2, comm_range=1.5, safety=safety)
    world = DmpcWorld(config)
    theta = np.array([[1.0, 1.0], [1.0, -1.0]])
    for _ in range(config.cycles):
        world.measure()
        world.advance(theta)
    return world


@pytest.mark.parametrize("dynamics", ["single", "double"])
def test_two_robots_head_on_collide_without_the_filter_and_not_with_it(dynamics):
    command = "velocity" if dynamics == "single" else "acceleration"
    speed, acceleration = default_bounds(1.0, 2.0)
    bound = speed if command == "velocity" else acceleration
    fil = SafetyFilter(SafetySettings(filter="cbf"), radius=0.2, comm_range=1.5, bound=bound, command=command)
    without, with_filter = head_on(dynamics, None), head_on(dynamics, fil)
    assert without.contacts.pairs == [(0, 1)]
    assert with_filter.contacts.pairs == [] and with_filter.safety.interventions > 0
    # 2 r + margin kept to within what the 10 ms sample-and-hold lets through (double: 4 mm here)
    assert np.nanmin(with_filter.min_distance) >= 0.4 + (0.05 - 1e-3 if dynamics == "single" else 0.04)
    # double integrators pushed together head-on creep into the margin (sample-and-hold); there the
    # braking barrier's square root can make the QP infeasible, and the fallback brakes
    assert with_filter.safety.infeasible <= (0 if dynamics == "single" else 0.05 * with_filter.safety.steps)


def test_the_controller_filters_its_commands():
    from curvetrack.dmpc import DmpcController, FixedTheta

    law = ParameterizedFieldLaw(curve_from_expression("x**2 + y**2 - 1"))
    fil = make(bound=default_bounds(1.0, 2.0)[0])
    controller = DmpcController(FixedTheta([0.5, 0.5], 2, 1.5), make_dynamics("single", law), safety=fil)
    positions = np.array([[1.0, 0.0], [1.0, 0.7]])
    theta = np.array([[1.0, 1.0], [1.0, -1.0]])
    raw = law.velocity(positions, theta)
    filtered = controller.velocity(positions, theta)
    assert controller.last_filter.interventions == 2 and not np.allclose(raw, filtered)
    assert np.array_equal(filtered, fil(positions, raw).command)
    double = DmpcController(FixedTheta([0.5, 0.5], 2, 1.5), make_dynamics("double", law),
                            safety=make("acceleration", bound=default_bounds(1.0, 2.0)[1]))
    acceleration = double.command(positions, np.array([[0.0, 1.0], [0.0, -1.0]]), theta, step=0.01)
    assert acceleration.shape == (2, 2) and double.last_filter.interventions == 2


def test_a_scenario_with_the_filter_reports_its_counts(tmp_path, run_main):
    out = tmp_path / "run"
    code, _, err = run_main(["run", SMALL, "--out", str(out), "-q", "--no-plots", "--set", "duration=3.0", "--set",
                             'mpc.solver="fast"', "--set", 'safety.filter="cbf"', "--set", 'robots.dynamics="double"'])
    assert code == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["safety_steps"] == 12 * 30 * 10 and metrics["safety_infeasible"] <= metrics["safety_interventions"]
    assert metrics["collisions"] == 0


BAD = [
    (["--set", "safety.margin=-0.1"], "safety.margin"),
    (["--set", "safety.gamma=-1.0"], "safety.gamma"),
    (["--set", "safety.gamma=0.0"], "safety.gamma"),
    (["--set", "safety.max_speed=0.0"], "safety.max_speed"),
    (["--set", "safety.max_acceleration=-2.0"], "safety.max_acceleration"),
    (["--set", 'safety.filter="rvo"'], "safety.filter"),
    (["--set", 'safety.barrier="linear"'], "safety.barrier"),
    (["--set", 'safety.filter="cbf"', "--set", "safety.margin=1.0"], "safety.margin"),
    (["--set", "safety.neighbours=0"], "safety.neighbours"),
]


@pytest.mark.parametrize("args, key", BAD, ids=[key + ":" + a[-1] for a, key in BAD])
def test_bad_safety_keys_are_refused_in_one_line_and_nothing_is_written(args, key, tmp_path, refused_in_one_line):
    out = tmp_path / "run"
    refused_in_one_line(["run", SMALL, "--out", str(out), *args], key, out)


def test_the_cascade_filters_the_fields_velocities_in_three_dimensions(tmp_path, run_main):
    """The same filter drops into the cascade: on the field's velocities at each 10 Hz refresh,
    in 3-D, bounded by v_max; quad-4 keeps its separation through the modulation, so the filter
    only counts."""
    out = tmp_path / "quad"
    code, _, err = run_main(["run", "scenarios/quad-4.toml", "--out", str(out), "-q", "--no-plots", "--set",
                             "duration=2.0", "--set", 'safety.filter="cbf"'])
    assert code == 0, err
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["safety_steps"] == 4 * 20 and metrics["collisions"] == 0
    code, _, err = run_main(["run", "scenarios/quad-4.toml", "--out", str(tmp_path / "bad"), "--set",
                             'safety.filter="cbf"', "--set", "safety.max_acceleration=2.0"])
    assert code == 2 and "safety.max_acceleration" in err and not (tmp_path / "bad").exists()


def test_the_filter_alone_keeps_quadrotors_apart_when_the_modulation_is_off(tmp_path, run_main):
    """quad-8 without the priority modulation (robots.avoidance = false) collides; the filter
    on the field's velocities alone keeps every pair apart."""
    found = {}
    for name in ("none", "cbf"):
        out = tmp_path / name
        code, _, err = run_main(["run", "scenarios/quad-8.toml", "--out", str(out), "-q", "--no-plots", "--set",
                                 "robots.avoidance=false", "--set", f'safety.filter="{name}"'])
        assert code == 0, err
        found[name] = json.loads((out / "metrics.json").read_text())
    assert found["none"]["collisions"] > 0
    assert found["cbf"]["collisions"] == 0 and found["cbf"]["min_pair_distance"] > 0.6


def _segment_min(dp: np.ndarray, dv: np.ndarray, h: float) -> np.ndarray:
    """The least |dp + t dv| over t in [0, h], exactly (a straight segment), per pair."""
    speed2 = np.sum(dv * dv, axis=-1)
    t = np.clip(-np.sum(dp * dv, axis=-1) / np.where(speed2 > 0, speed2, 1.0), 0.0, h)
    return np.linalg.norm(dp + t[..., None] * dv, axis=-1)


@pytest.mark.parametrize("gamma", [5.0, 50.0, 100.0, 150.0, 1000.0])
def test_single_integrators_keep_the_margin_between_the_sub_steps_too(gamma):
    """Sampled-data safety, single integrators: with a held velocity |dp + t dv|^2 >= |dp|^2 +
    2 t dp.dv, and the pair's barrier condition 2 dp.dv >= -gamma h gives, for gamma dt <= 1,
    |dp(t)|^2 >= D^2 + (1 - gamma t) h >= D^2 at every t of the sub-step, not only at its end.
    The filter told the step caps its rate at 1 / step. Two robots driven head-on at full speed,
    integrated exactly: the exact straight segments between the 10 ms sub-steps never come
    inside 2 r + margin. Without the step (no cap), a rate above 1 / step lets them in."""
    speed = default_bounds(1.0, 2.0)[0]
    fil = SafetyFilter(SafetySettings(filter="cbf", gamma=gamma), radius=0.2, comm_range=1.5, bound=speed,
                       command="velocity")
    h, D = 0.01, 0.4 + 0.05
    assert fil.rate(h) == min(gamma, 1 / h) and fil.rate(None) == gamma

    def closest(step, trials=5):
        rng = np.random.default_rng(5)
        least = np.inf
        for _ in range(trials):
            p = np.array([[-0.6, 0.0], [0.6, 0.0]]) + rng.normal(0.0, 0.02, (2, 2))
            for _ in range(200):
                wanted = np.clip(-(p - p[::-1]) * 10.0, -speed, speed)  # straight at each other, saturated
                u = fil(p, wanted, step=step).command
                least = min(least, float(_segment_min(p[0] - p[1], u[0] - u[1], h)))
                p = p + h * u  # the exact integration of a held velocity
        return least

    assert closest(h) >= D - 1e-9
    if gamma * h > 1.2:
        assert closest(None) < D - 1e-3  # the uncapped rate overshoots within a sub-step


def _stopping_gaps(p, v, a_max: float, D: float, tau: float):
    """Every pair's stopping gap h (N, N) as docs/explanation/safety.md writes it (a second,
    NumPy, implementation): |dp| - D - eps - S(|v_i|) - S(|v_j|), S(s) = s^2 / (2 a_max) + s tau / 2,
    eps = (1/4 + sqrt(2)) a_max tau^2 (planar)."""
    speed = np.linalg.norm(v, axis=1)
    stop = speed**2 / (2 * a_max) + speed * tau / 2
    gap = np.linalg.norm(p[:, None] - p[None], axis=2) - D - (0.25 + np.sqrt(2)) * a_max * tau**2
    h = gap - stop[:, None] - stop[None]
    np.fill_diagonal(h, np.inf)
    return h


def _safe_crowd(rng, n: int, a_max: float, D: float, tau: float):
    """n robots in a small box, at least D + 0.02 apart, with velocities scaled until every
    pair's stopping gap is at least zero."""
    p = np.zeros((0, 2))
    while len(p) < n:
        c = rng.uniform(-1.6, 1.6, 2)
        if len(p) == 0 or np.min(np.linalg.norm(p - c, axis=1)) > D + 0.02:
            p = np.vstack([p, c])
    v = rng.normal(0.0, 0.8, (n, 2))
    while _stopping_gaps(p, v, a_max, D, tau).min() < 0:
        v *= 0.8
    return p, v


@pytest.mark.parametrize("solver", ["exact", "proxsuite"])
def test_the_stopping_barrier_keeps_every_gap_over_each_sub_step(solver):
    """barrier = "stopping", sampled-data: from random crowds of 12 (every stopping gap >= 0),
    20 sub-steps of random commands each (half of them three times the box, clipped), filtered
    and integrated exactly: every pair's gap after each sub-step is at least (1 - gamma tau) of
    what it was, the distance between the samples (21 points each) never under 2 r + margin, no QP
    infeasible, braking meets every QP row, the box holds."""
    a_max, tau = default_bounds(1.0, 2.0)[1], 0.01
    fil = SafetyFilter(SafetySettings(filter="cbf", barrier="stopping", solver=solver), radius=0.2, comm_range=1.5,
                       bound=a_max, command="acceleration")
    rng = np.random.default_rng(11)
    worst_gap, worst_distance, infeasible = np.inf, np.inf, 0
    for _ in range(40 if solver == "exact" else 10):
        p, v = _safe_crowd(rng, 12, a_max, fil.distance, tau)
        src, _, a, b = fil.constraints(p, v, step=tau)
        assert len(src) > 0
        assert np.all(np.einsum("ek,ek->e", a, fil.brake(v, tau)[src]) <= b + 1e-9 * (1 + np.abs(b)))
        for _ in range(20):
            wanted = np.clip(rng.uniform(-a_max, a_max, (12, 2)) * rng.choice([1.0, 3.0], (12, 1)), -a_max, a_max)
            result = fil(p, wanted, v, step=tau)
            u = result.command
            assert np.all(np.abs(u) <= a_max * (1 + 1e-9))
            infeasible += result.infeasible
            for t in np.linspace(0.0, tau, 21)[1:]:
                q = p + v * t + u * t * t / 2
                d = np.linalg.norm(q[:, None] - q[None], axis=2)
                np.fill_diagonal(d, np.inf)
                worst_distance = min(worst_distance, d.min() - fil.distance)
            before = _stopping_gaps(p, v, a_max, fil.distance, tau)
            p, v = p + v * tau + u * tau * tau / 2, v + u * tau
            after = _stopping_gaps(p, v, a_max, fil.distance, tau)
            pairs = np.isfinite(before)
            worst_gap = min(worst_gap, float(np.min(after[pairs] - (1 - 5.0 * tau) * before[pairs])))
    assert worst_gap >= -1e-9 and worst_distance >= 0.0
    if solver == "exact":  # ProxQP can stop short where the feasible set is a sliver around braking
        assert infeasible == 0


def test_the_stopping_barrier_keeps_head_on_double_integrators_out_of_the_margin():
    """The braking barrier lets head-on double integrators creep 4 mm into the margin and then
    finds its QP infeasible; the stopping barrier keeps them outside, never infeasible."""
    acceleration = default_bounds(1.0, 2.0)[1]
    fil = SafetyFilter(SafetySettings(filter="cbf", barrier="stopping"), radius=0.2, comm_range=1.5,
                       bound=acceleration, command="acceleration")
    world = head_on("double", fil)
    assert world.contacts.pairs == [] and world.safety.infeasible == 0 and world.safety.interventions > 0
    assert np.nanmin(world.min_distance) >= 0.45


def _path_min(dp: np.ndarray, dv: np.ndarray, du: np.ndarray, h: float) -> float:
    """The least |dp + t dv + t^2 du / 2| over t in [0, h] for one pair: |.|^2 is a quartic in t,
    minimised at the ends and at the real roots in (0, h) of its derivative (a cubic)."""
    c2, c1, c0 = du / 2, dv, dp  # the relative position's polynomial coefficients
    quartic = np.polynomial.Polynomial([c0 @ c0, 2 * c0 @ c1, c1 @ c1 + 2 * c0 @ c2, 2 * c1 @ c2, c2 @ c2])
    roots = quartic.deriv().roots()
    times = [0.0, h] + [r.real for r in roots if abs(r.imag) < 1e-12 and 0.0 < r.real < h]
    return float(np.sqrt(max(0.0, min(quartic(t) for t in times))))


@pytest.mark.parametrize("solver", ["exact", "proxsuite"])
def test_head_on_double_integrators_keep_the_margin_between_the_sub_steps(solver):
    """Done when of issue 28: two double integrators driven straight at each other at full
    acceleration, from rest and at full speed, filtered by the stopping barrier and integrated
    exactly (a held acceleration): the exact path between the 10 ms sub-steps (a quartic's
    minimum) never comes inside 2 r + margin (to 1e-6 m), and the filter is never infeasible."""
    a_max, tau = default_bounds(1.0, 2.0)[1], 0.01
    fil = SafetyFilter(SafetySettings(filter="cbf", barrier="stopping", solver=solver), radius=0.2, comm_range=1.5,
                       bound=a_max, command="acceleration")
    rng = np.random.default_rng(5)
    least, infeasible = np.inf, 0
    for start_speed in (0.0, 1.0, 1.4):
        p = np.array([[-0.74, 0.0], [0.74, 0.0]]) + rng.normal(0.0, 0.005, (2, 2))
        v = np.array([[start_speed, 0.0], [-start_speed, 0.0]])
        for _ in range(400):
            wanted = np.clip(-(p - p[::-1]) * 100.0, -a_max, a_max)  # straight at each other, saturated
            result = fil(p, wanted, v, step=tau)
            u = result.command
            infeasible += result.infeasible
            least = min(least, _path_min(p[0] - p[1], v[0] - v[1], u[0] - u[1], tau))
            p, v = p + v * tau + u * tau * tau / 2, v + u * tau
    assert least >= fil.distance - 1e-6, least
    assert least < fil.distance + 0.01  # they were pushed all the way to the margin
    assert infeasible == 0


def test_unicycles_points_ahead_keep_the_margin_between_the_sub_steps():
    """Sampled-data safety, unicycles: with (v, omega) held, the point ahead's velocity turns at
    omega, so it strays at most |omega| |u| t^2 / 2 from the straight segment the barrier counts
    on; the filter keeps that much more distance (``turn_rate``). Integrated exactly (arcs) and
    sampled 50 times per sub-step: two unicycles whose points ahead are driven at each other,
    off-centre and turning (limits that do not bind), never come inside 2 (r + l) + margin; a point
    ahead sliding past a standing one, its velocity turning towards it, comes 1 mm inside without
    the room (``turn_rate`` None) and not with it."""
    from curvetrack.dynamics.planar import UnicycleLimits

    law = ParameterizedFieldLaw(curve_from_expression("x**2 + y**2 - 1"))
    limits = UnicycleLimits(max_speed=5.0, max_turn_rate=60.0, look_ahead=0.05)
    plant = make_dynamics("unicycle", law, limits=limits)
    h, speed = 0.01, 1.0

    def make_filter(turn_rate):
        return SafetyFilter(SafetySettings(filter="cbf", gamma=1 / h), radius=0.2 + limits.look_ahead, comm_range=1.5,
                            bound=speed, command="velocity", turn_rate=turn_rate)

    def run(fil, x, steps, push):
        least = np.inf
        for _ in range(steps):
            q = plant.point(x)
            u = fil(q, push(q), step=h).command
            v, omega = plant.controls(x, u).T
            assert np.all(np.abs(omega) < limits.max_turn_rate) and np.all(v < limits.max_speed)
            for t in np.linspace(0.0, h, 51)[1:]:
                p = plant.point(plant.hold(x, u, t))
                least = min(least, float(np.linalg.norm(p[0] - p[1])))
            x = plant.hold(x, u, h)
        return least

    fil = make_filter(limits.max_turn_rate)
    D = fil.distance
    rng = np.random.default_rng(7)
    for _ in range(6):  # head-on, off-centre, turning
        x = np.array([[-0.8, 0.0, rng.uniform(-1.2, 1.2)], [0.8, 0.05, np.pi + rng.uniform(-1.2, 1.2)]])
        least = run(fil, x, 120, lambda q: np.clip(-(q - q[::-1]) * 10.0 + [[0.0, 0.8], [0.0, -0.8]], -speed, speed))
        assert least >= D - 1e-6, (least, D)
    # sliding past: point 0 at D from point 1, its velocity (0, 1) tangential, its body facing +x, so
    # that omega = 1 / l = 20 rad/s turns that velocity towards point 1 (on its -x side)
    l = limits.look_ahead  # noqa: E741
    x = np.array([[D - l + 1e-9, 0.0, 0.0], [-l, 0.0, 0.0]])
    slide = lambda q: np.array([[0.0, 1.0], [0.0, 0.0]])  # noqa: E731
    assert run(make_filter(None), x, 1, slide) < D - 5e-4
    assert run(fil, x, 1, slide) >= D - 1e-6
