"""Obstacles (docs/explanation/obstacles.md), held against truth: the geometry against brute force
on sampled boundaries, the three implementations of the core distance (NumPy, CasADi, the fast
backend's C) against each other, the two OCP backends against each other with obstacles, the
hard constraint against its definition, the safety filter's two QP solvers against each other
and its guarantee against an integrated trajectory, and obstacles out of range against a run
without them."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from curvetrack.dmpc.blocks import compose
from curvetrack.experiments.runner import run_scenario
from curvetrack.mpc.backends import IpoptBackend
from curvetrack.mpc.fast import FastBackend
from curvetrack.mpc.problem import build_central_problem, build_local_problem, pair_mask
from curvetrack.obstacles import (
    Body,
    ObstaclesSettings,
    ObstacleTable,
    blocked_share,
    build_obstacles,
    core_distance,
    core_distance_sx,
    surface_distance,
)
from curvetrack.safety.barrier import SafetySettings
from curvetrack.safety.filter import SafetyFilter
from curvetrack.scenario.load import load_scenario, validate
from curvetrack.sim.contacts import ObstacleLog

OBSTACLES = "scenarios/dmpc-obstacles.toml"


def _convex(rng, count: int) -> np.ndarray:
    angles = np.sort(rng.uniform(0, 2 * np.pi, count))
    return np.stack([np.cos(angles), np.sin(angles)], axis=1) * rng.uniform(0.5, 1.5)


def _boundary(vertices: np.ndarray, per_edge: int = 4000) -> np.ndarray:
    t = np.linspace(0, 1, per_edge, endpoint=False)[:, None]
    return np.concatenate([a + t * (b - a) for a, b in zip(vertices, np.roll(vertices, -1, axis=0))])


def test_core_distance_is_the_distance_to_the_boundary_outside_and_zero_inside():
    rng = np.random.default_rng(3)
    for _ in range(20):
        vertices = _convex(rng, int(rng.integers(3, 9)))
        points = rng.uniform(-2.5, 2.5, size=(200, 2))
        D, q, inside = core_distance(points, vertices)
        edge = _boundary(vertices)
        brute = np.min(np.sum((points[:, None] - edge[None]) ** 2, axis=2), axis=1)
        assert np.allclose(np.sqrt(D[~inside]), np.sqrt(brute[~inside]), atol=2e-3)
        assert np.all(D[inside] == 0)
        # a point strictly inside a convex polygon is a convex combination: its sign test agrees
        from matplotlib.path import Path

        assert np.array_equal(inside, Path(vertices).contains_points(points, radius=-1e-12)) or \
            np.mean(inside == Path(vertices).contains_points(points)) > 0.99


def test_casadi_core_distance_is_the_numpy_one():
    rng = np.random.default_rng(4)
    p, offset = ca.SX.sym("p", 2), ca.SX.sym("c", 2)
    for count in (1, 3, 5, 8):
        vertices = _convex(rng, count) if count > 1 else np.zeros((1, 2))
        f = ca.Function("D", [p, offset], [core_distance_sx(p, vertices, offset)])
        centre = rng.normal(size=2)
        points = rng.uniform(-2, 2, size=(100, 2)) + centre
        expected = core_distance(points - centre, vertices)[0]
        got = np.array([float(f(x, centre)) for x in points])
        assert np.allclose(got, expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("shape", ["sphere", "cylinder", "box"])
def test_3d_signed_distances_against_sampled_surfaces(shape):
    rng = np.random.default_rng(5)
    body = {"sphere": Body("sphere", radius=0.7), "cylinder": Body("cylinder", radius=0.5, half=np.array([0, 0, 1.0])),
            "box": Body("box", half=np.array([0.4, 0.7, 0.3]))}[shape]
    # the surface, sampled densely
    u = rng.uniform(size=(200000, 2))
    if shape == "sphere":
        direction = rng.normal(size=(200000, 3))
        surface = 0.7 * direction / np.linalg.norm(direction, axis=1, keepdims=True)
    elif shape == "cylinder":
        side = np.stack([0.5 * np.cos(2 * np.pi * u[:, 0]), 0.5 * np.sin(2 * np.pi * u[:, 0]), 2 * u[:, 1] - 1], 1)
        r = 0.5 * np.sqrt(u[:, 1])
        caps = np.stack([r * np.cos(2 * np.pi * u[:, 0]), r * np.sin(2 * np.pi * u[:, 0]), np.sign(u[:, 0] - 0.5)], 1)
        surface = np.concatenate([side, caps])
    else:
        faces = rng.integers(0, 3, 200000)
        surface = rng.uniform(-1, 1, size=(200000, 3)) * body.half
        surface[np.arange(200000), faces] = np.sign(rng.uniform(-1, 1, 200000)) * body.half[faces]
    points = rng.uniform(-2, 2, size=(300, 3))
    signed, normal = surface_distance(points, body, np.zeros(3))
    brute = np.min(np.linalg.norm(points[:, None] - surface[None, ::10], axis=2), axis=1)
    assert np.allclose(np.abs(signed), brute, atol=0.05)
    assert np.allclose(np.linalg.norm(normal, axis=1), 1.0)
    # the normal is the distance's gradient
    h = 1e-6
    outside = signed > 0.05
    moved = surface_distance(points[outside] + h * normal[outside], body, np.zeros(3))[0]
    assert np.allclose((moved - signed[outside]) / h, 1.0, atol=1e-4)


def _problem_inputs(blocks, m: int, rng):
    d = blocks.plant.state_dim
    x0 = np.zeros((m, d))
    x0[:, :2] = np.array([[0.2, 0.0], [0.3, 0.6], [-0.6, 0.2], [-1.8, -0.8]])[:m]
    if d == 4:
        x0[:, 2:] = 0.3 * rng.normal(size=(m, 2))
    return x0


def _scenario(*sets):
    return load_scenario(OBSTACLES, ["robots.count=4", 'obstacle=[{shape = "circle", center = [1.2, 0.0], radius = 0.4},'
                                     '{shape = "polygon", vertices = [[-2.0, -2.0], [-1.0, -2.0], [-1.5, -1.0]],'
                                     ' velocity = [0.2, 0.1]}]', *sets])


@pytest.mark.parametrize("dynamics", ["single", "double"])
@pytest.mark.parametrize("scheme", ["exponential", "set"])
def test_fast_cost_is_the_casadi_cost_with_obstacles(dynamics, scheme):
    blocks = compose(_scenario(f"robots.dynamics={dynamics}", f"mpc.avoidance={scheme}"))
    rng = np.random.default_rng(6)
    problem = build_local_problem(blocks.plant, blocks.ocp, 2)
    x0 = _problem_inputs(blocks, 3, rng)
    centres, known = blocks.obstacles.horizon(x0[:1, :2], 2.0, blocks.ocp.dt, blocks.ocp.steps)
    params = np.concatenate([x0.ravel(), rng.normal(size=6) * 0.1, rng.normal(size=6) * 0.2, centres[0].ravel(),
                             known[0]])
    theta = rng.uniform(-1, 1, size=(8, 6))
    fast = FastBackend().evaluate(problem, np.repeat(params[None], 8, axis=0), theta)
    f = problem.cost_function()
    grad = ca.Function("g", [problem.theta, problem.param], [ca.gradient(problem.cost, problem.theta)])
    for k in range(8):
        assert fast[0][k] == pytest.approx(float(f(theta[k], params)), rel=1e-12, abs=1e-12)
        assert np.allclose(fast[1][k], np.asarray(grad(theta[k], params)).ravel(), rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("mode", ["cost", "constraint"])
def test_ipopt_and_fast_agree_with_obstacles(mode):
    rng = np.random.default_rng(7)
    blocks = compose(_scenario(f"mpc.obstacles={mode}"))
    ocp = blocks.ocp
    x0 = _problem_inputs(blocks, 4, rng)
    centres, known = blocks.obstacles.horizon(x0[:, :2], 0.0, ocp.dt, ocp.steps)
    local = build_local_problem(blocks.plant, ocp, 1)
    local_params = np.concatenate([x0[:2].ravel(), np.zeros(8), centres[0].ravel(), known[0]])[None]
    central = build_central_problem(blocks.plant, ocp, 4)
    central_params = np.concatenate([x0.ravel(), pair_mask(4, np.array([0, 0]), np.array([1, 2])), centres[0].ravel(),
                                     known.ravel()])[None]
    for problem, params in ((local, local_params), (central, central_params)):
        start = np.full((1, problem.n_theta), 0.5)
        reference, fast = IpoptBackend().solve(problem, params, start), FastBackend().solve(problem, params, start)
        assert reference.success[0] and fast.success[0], (reference.status, fast.status)
        assert np.allclose(reference.theta, fast.theta, atol=1e-6)
        assert fast.cost[0] == pytest.approx(reference.cost[0], rel=1e-7)
        if mode == "constraint":
            g = ca.Function("g", [problem.theta, problem.param], [problem.constraints])
            assert np.min(np.asarray(g(fast.theta[0], params[0]))) >= -1e-6


def test_constraint_holds_where_the_cost_alone_lets_the_prediction_in():
    """A robot heading at an obstacle on the curve: with the constraint every predicted centre
    keeps r + R + margin from the obstacle's; both backends say infeasible when it cannot."""
    blocks = compose(_scenario("mpc.obstacles=constraint", "robots.count=1", "robots.positions=[[0.3, 0.0]]"))
    problem = build_local_problem(blocks.plant, blocks.ocp, 0)
    g = ca.Function("g", [problem.theta, problem.param], [problem.constraints])

    def params_at(x):
        centres, known = blocks.obstacles.horizon(np.array([x]), 0.0, blocks.ocp.dt, blocks.ocp.steps)
        return np.concatenate([x, [0, 0, 0, 0], centres[0].ravel(), known[0]])[None]

    for backend in (IpoptBackend(), FastBackend()):
        solved = backend.solve(problem, params_at([0.3, 0.0]), np.array([[1.0, 0.0]]))
        assert solved.success[0] and np.min(np.asarray(g(solved.theta[0], params_at([0.3, 0.0])[0]))) >= -1e-6
        stuck = backend.solve(problem, params_at([0.55, 0.0]), np.array([[0.5, 0.5]]))  # inside the margin already
        assert not stuck.success[0]
    assert FastBackend().solve(problem, params_at([0.55, 0.0]), np.array([[0.5, 0.5]])).status[0] == "infeasible"


def _filters(command, barrier, obstacles):
    made = [SafetyFilter(SafetySettings(filter="cbf", barrier=barrier, solver=solver), radius=0.3, comm_range=1.5,
                         bound=1.4, command=command, obstacles=obstacles) for solver in ("exact", "proxsuite")]
    return made


@pytest.mark.parametrize("command, barrier", [("velocity", "braking"), ("acceleration", "braking"),
                                              ("acceleration", "second-order"), ("acceleration", "stopping")])
def test_filter_solvers_agree_on_obstacle_rows(command, barrier):
    obstacles = build_obstacles([ObstacleTable(shape="circle", center=[0, 0], radius=0.5),
                                 ObstacleTable(shape="polygon", vertices=[[2, 0], [3, 0], [2.5, 1]], velocity=[0.1, 0])])
    exact, reference = _filters(command, barrier, obstacles)
    rng = np.random.default_rng(8)
    changed = 0
    for _ in range(150):
        p = rng.uniform(-1.5, 3.5, size=(1, 2))
        if obstacles.distances(p, 1.0)[0].min() < 0.4:
            continue
        u, v = rng.normal(size=(1, 2)), 0.5 * rng.normal(size=(1, 2))
        a, b = exact(p, u, v, step=0.01, t=1.0), reference(p, u, v, step=0.01, t=1.0)
        assert a.status[0] == b.status[0] or {a.status[0], b.status[0]} <= {0, 1}
        if a.status[0] < 2:
            assert np.allclose(a.command, b.command, atol=1e-7)
        changed += a.status[0] == 1
    assert changed > 20


@pytest.mark.parametrize("shape", ["circle", "polygon", "moving"])
def test_filter_keeps_a_single_integrator_out_of_an_obstacle(shape):
    """Driven straight at it at full speed, integrated exactly between filter steps (held
    velocity): never closer than r + margin - the sampling's creep."""
    table = {"circle": dict(shape="circle", center=[0, 0], radius=0.5),
             "polygon": dict(shape="polygon", vertices=[[-0.5, -0.5], [0.5, -0.5], [0.4, 0.6]]),
             "moving": dict(shape="circle", radius=0.5, path=["0.3 * sin(t)", "0"])}[shape]
    obstacles = build_obstacles([ObstacleTable(**table)])
    exact, _ = _filters("velocity", "braking", obstacles)
    for start in ([-3.0, 0.05], [0.1, 3.0], [2.5, -2.0]):
        p, h, closest = np.array([start]), 0.01, np.inf
        for k in range(600):
            toward = -p / np.linalg.norm(p) * 1.4
            u = exact(p, toward, step=h, t=k * h).command
            for s in np.linspace(0, h, 5)[1:]:  # between steps, exactly
                closest = min(closest, obstacles.distances(p + s * u, k * h + s)[0].min())
            p = p + h * u
        assert closest >= 0.3 + 0.05 - 0.02, closest
        assert closest < 0.5  # it did go close: the barrier held it, not distance


def test_obstacle_log_sees_a_contact_between_cycle_samples():
    obstacles = build_obstacles([ObstacleTable(shape="circle", center=[0, 0], radius=0.2)])
    log = ObstacleLog(obstacles, radius=0.3)
    x = np.linspace(-1, 1, 11)  # one robot crossing; the cycle samples (ends) are far from it
    positions = np.stack([x, np.full_like(x, 0.45)], axis=1)[None, :, None, :]
    closest = log.blocks(positions, np.linspace(0, 1, 11)[None])
    assert log.pairs == [(0, 0)] and closest[0] == pytest.approx(0.25)
    assert log.first_contact_s["0-0"] == pytest.approx(0.4)  # |(-0.2, 0.45)| - 0.2 = 0.29 < 0.3


def test_blocked_share_of_a_circle_is_the_analytic_arc():
    lines = [np.stack([2 * np.cos(a), 2 * np.sin(a)], axis=1) for a in [np.linspace(0, 2 * np.pi, 20001)]]
    for R in (0.2, 0.5, 1.0):
        obstacles = build_obstacles([ObstacleTable(shape="circle", center=[2.0, 0.0], radius=R)])
        share = blocked_share(lines, obstacles, 0.3, [0.0])[0]
        assert share == pytest.approx(2 * np.arcsin((R + 0.3) / 4) / np.pi, abs=1e-4)


def test_obstacles_out_of_range_change_nothing():
    """Obstacles no robot ever senses: the same theta, cycle by cycle, as without them."""
    base = ["robots.count=6", "duration=6.0", 'mpc.solver="fast"']
    far = ['obstacle=[{shape = "circle", center = [30.0, 30.0], radius = 1.0}, {shape = "polygon", vertices = '
           '[[-30, -30], [-29, -30], [-29.5, -29]]}]', "obstacles.sensing_range=2.0"]
    for scheme in ("exponential", "set"):
        with_them = run_scenario(load_scenario(OBSTACLES, [*base, *far, f"mpc.avoidance={scheme}"]))
        without = run_scenario(load_scenario(OBSTACLES, [*base, "obstacle=[]", f"mpc.avoidance={scheme}"]))
        assert np.array_equal(with_them.arrays["theta"], without.arrays["theta"])
        assert with_them.metrics.min_obstacle_distance > 20 and without.metrics.min_obstacle_distance is None


def test_seeded_starts_keep_clear_of_obstacles():
    scenario = load_scenario(OBSTACLES, ["robots.count=40", 'obstacle=[{shape = "circle", center = [0.0, 1.0], '
                                         'radius = 2.0}]'])
    blocks = compose(scenario)
    separation = scenario.robots.separation  # seeded starts keep half of it from every surface
    assert blocks.obstacles.distances(blocks.initial_positions, 0.0)[0].min() >= separation / 2 - 1e-12


def test_a_polygon_given_clockwise_is_the_same_obstacle():
    ccw = build_obstacles([ObstacleTable(shape="polygon", vertices=[[0, 0], [2, 0], [1, 1.5]])])
    cw = build_obstacles([ObstacleTable(shape="polygon", vertices=[[1, 1.5], [2, 0], [0, 0]])])
    points = np.random.default_rng(9).uniform(-1, 3, size=(50, 2))
    assert np.allclose(ccw.distances(points, 0.0)[0], cw.distances(points, 0.0)[0])


def test_scenario_refuses_3d_shapes_in_the_plane():
    with pytest.raises(Exception, match="not a shape in the plane"):
        validate({"kind": "dmpc", "curve": {"name": "circle"},
                  "obstacle": [{"shape": "box", "center": [0, 0, 0], "size": [1, 1, 1]}]})


def test_orca_keeps_single_integrators_out_of_its_polygons():
    """ORCA (RVO2) with the obstacles as its own polygons: robots driven straight at a disc and a
    triangle stop at them (ORCA does not plan round), never closer than r to a surface."""
    from curvetrack.safety.orca import OrcaFilter, orca_polygons

    obstacles = build_obstacles([ObstacleTable(shape="circle", center=[0, 0], radius=0.5),
                                 ObstacleTable(shape="polygon", vertices=[[2, -0.5], [3, -0.5], [2.5, 0.6]])])
    polygons = orca_polygons(obstacles, 0.05)
    assert np.all(obstacles.distances(polygons[0], 0.0)[0][:, 0] >= 0.05 - 1e-9)  # the 16-gon holds the disc
    orca = OrcaFilter(SafetySettings(filter="orca"), radius=0.3, comm_range=1.5, bound=1.0, obstacles=obstacles)
    p, h, closest = np.array([[-2.5, 0.05], [5.0, 0.02]]), 0.01, np.inf
    for k in range(900):
        goal = np.array([[5.0, 0.0], [-2.5, 0.0]])
        wanted = (goal - p) / np.maximum(np.linalg.norm(goal - p, axis=1, keepdims=True), 1e-9)
        u = orca(p, wanted, step=h).command
        p = p + h * u
        closest = min(closest, obstacles.distances(p, 0.0)[0].min())
    assert 0.3 - 1e-3 <= closest < 0.45  # held at the obstacle, not kept away by distance


def test_filter_keeps_3d_velocities_out_of_a_pillar_and_a_box():
    obstacles = build_obstacles([ObstacleTable(shape="cylinder", center=[0, 0], radius=0.3, z=[-2, 2]),
                                 ObstacleTable(shape="box", center=[2.0, 0.0, 0.0], size=[0.5, 0.5, 0.5])], dim=3)
    exact = SafetyFilter(SafetySettings(filter="cbf"), radius=0.3, comm_range=1.4, bound=0.4, command="velocity",
                         dim=3, obstacles=obstacles)
    reference = SafetyFilter(SafetySettings(filter="cbf", solver="proxsuite"), radius=0.3, comm_range=1.4, bound=0.4,
                             command="velocity", dim=3, obstacles=obstacles)
    p, h, closest = np.array([[-2.0, 0.02, 0.5], [2.0, 2.0, 0.01]]), 0.01, np.inf
    for k in range(1500):
        target = np.array([[2.0, 0.0, 0.5], [2.0, -2.0, 0.0]])
        wanted = 0.4 * (target - p) / np.maximum(np.linalg.norm(target - p, axis=1, keepdims=True), 1e-9)
        a, b = exact(p, wanted, t=k * h), reference(p, wanted, t=k * h)
        assert np.allclose(a.command, b.command, atol=1e-7)
        p = p + h * a.command
        closest = min(closest, obstacles.distances(p, 0.0)[0].min())
    assert 0.3 + 0.05 - 0.01 <= closest < 0.5


def test_the_cascade_field_never_heads_into_an_obstacle_near_it():
    """Property over random positions: within r~ + epsilon of a surface the commanded velocity has
    no inward component; beyond range R the obstacle changes nothing."""
    from curvetrack.curves.spatial import space_curve_from_expressions
    from curvetrack.fields.cascade import FieldSettings, ModulatedField

    curve = space_curve_from_expressions("0.3*x**4 - 0.03*x**2*y**2 + 0.3*y**4 - 1", "z + 0.5*(y**2 + x**2) - 1")
    obstacles = build_obstacles([ObstacleTable(shape="cylinder", center=[0.0, 1.35], radius=0.25, z=[-1, 3]),
                                 ObstacleTable(shape="sphere", center=[1.3, 0.0, 0.1], radius=0.3)], dim=3)
    settings = FieldSettings()
    plain, guarded = ModulatedField(curve, settings), ModulatedField(curve, settings, obstacles=obstacles)
    rng = np.random.default_rng(11)
    points = rng.uniform([-2, -1, -1], [2, 3, 2], size=(4000, 3))
    points = points[np.all(obstacles.distances(points, 0.0)[0] > 0.05, axis=1)]
    for chunk in np.array_split(points, 40):  # robots far apart: no pair modulation between them
        for p in chunk:
            command = guarded.command(p[None], 0.0).velocity[0]
            signed, normal = obstacles.distances(p[None], 0.0)
            close = signed[0] <= settings.augmented_radius + settings.epsilon
            assert np.all(normal[0][close] @ command >= -1e-12)
            if np.all(signed[0] > settings.range):
                assert np.array_equal(command, plain.command(p[None], 0.0).velocity[0])


def test_quad_obstacles_flies_clear_of_the_pillar():
    result = run_scenario(load_scenario("scenarios/quad-obstacles.toml", ["duration=12.0"]))
    m = result.metrics
    assert m.obstacle_collisions == 0 and m.lost_vehicles == 0 and m.collisions == 0
    assert m.min_obstacle_distance > 0.3 and 0 < m.curve_blocked < 0.5


@pytest.mark.parametrize("solver", ["fast", "ipopt"])
def test_centralized_mode_keeps_out_of_obstacles(solver):
    result = run_scenario(load_scenario(OBSTACLES, ["robots.count=4", 'mpc.mode="centralized"', f'mpc.solver="{solver}"',
                                                    "mpc.obstacles=constraint", "duration=3.0",
                                                    "robots.positions=[[0.45, -0.1], [-0.8, 1.2], [0.5, -1.0], [2.0, -1.6]]"]))
    m = result.metrics
    assert m.obstacle_collisions == 0 and m.solves == 30
    assert m.min_obstacle_distance >= 0.3 + 0.05 - 0.01


def test_the_horizon_holds_each_obstacle_where_it_will_be():
    obstacles = build_obstacles([ObstacleTable(shape="circle", center=[1.0, 2.0], radius=0.3, velocity=[0.5, -0.25]),
                                 ObstacleTable(shape="circle", radius=0.3, path=["cos(t)", "sin(2 * t)"]),
                                 ObstacleTable(shape="circle", center=[3.0, 3.0], radius=0.3)],
                                ObstaclesSettings(sensing_range=1.0))
    centres, known = obstacles.horizon(np.array([[2.0, 2.2], [9.0, 9.0]]), 2.0, 0.1, 10)
    times = 2.0 + 0.1 * np.arange(11)
    assert centres.shape == (2, 3, 11, 2)
    assert np.allclose(centres[0, 0], np.array([1.0, 2.0]) + times[:, None] * [0.5, -0.25])
    assert np.allclose(centres[1, 1], np.stack([np.cos(times), np.sin(2 * times)], axis=1))
    assert np.allclose(centres[0, 2], [3.0, 3.0])
    # which a robot knows: those within the sensing range of its surface at the cycle's start
    # obstacle 0 is at (2, 1.5) at t = 2: 0.4 m from robot 0; obstacle 2 0.98 m; obstacle 1 far
    assert np.array_equal(known, [[1.0, 0.0, 1.0], [0.0, 0.0, 0.0]])


def test_tune_counts_a_touched_obstacle_as_a_collision():
    from curvetrack.studies.tune import score_runs

    runs = [{"collisions": 0, "obstacle_collisions": 2, "W_final": 1.0}, {"collisions": 1, "W_final": 0.5}]
    score = score_runs(runs, ("W_final",))
    assert score.collisions == 3 and not score.feasible


def test_the_texts_repulsion_field_adds_gain_times_its_weight_along_the_normal():
    from curvetrack.curves.spatial import space_curve_from_expressions
    from curvetrack.fields.cascade import FieldSettings, ModulatedField, ObstacleRule

    curve = space_curve_from_expressions("x**2 + y**2 - 4", "z - 1")
    obstacles = build_obstacles([ObstacleTable(shape="sphere", center=[2.0, 0.0, 1.0], radius=0.3)], dim=3)
    settings = FieldSettings(v_max=100.0)  # no saturation in the way
    plain = ModulatedField(curve, settings)
    pushed = ModulatedField(curve, settings, obstacles=obstacles, obstacle_rule=ObstacleRule(cascade="repulsion",
                                                                                             gain=0.5))
    for gap in (0.2, 0.6, 0.9, 1.2, 1.5):  # from the sphere's surface, along +y
        p = np.array([[2.0, 0.3 + gap, 1.0]])
        added = pushed.command(p, 0.0).velocity[0] - plain.command(p, 0.0).velocity[0]
        weight = min(1.0, max(0.0, (settings.range - gap) / (settings.range - settings.augmented_radius))) ** 2
        assert np.allclose(added, [0.0, 0.5 * weight, 0.0], atol=1e-12)


@pytest.mark.parametrize("shape", ["circle", "polygon"])
def test_the_stopping_barrier_keeps_a_double_integrator_off_a_static_obstacle_between_sub_steps(shape):
    """Sampled-data safety at a static convex obstacle (the stopping barrier: the distance to a
    convex body is convex, so its tangent bounds it from below): a double integrator driven at
    the obstacle at full acceleration, from several speeds and angles, filtered and integrated
    exactly; its distance to the surface, sampled 40 times per 10 ms sub-step, never below
    r + margin (to 1e-6 m), and the filter never infeasible."""
    table = (ObstacleTable(shape="circle", center=[0, 0], radius=0.5) if shape == "circle" else
             ObstacleTable(shape="polygon", vertices=[[-0.5, -0.6], [0.6, -0.4], [0.3, 0.7], [-0.6, 0.4]]))
    obstacles = build_obstacles([table])
    a_max, tau = 5.66, 0.01
    fil = SafetyFilter(SafetySettings(filter="cbf", barrier="stopping"), radius=0.3, comm_range=1.5, bound=a_max,
                       command="acceleration", obstacles=obstacles)
    least, infeasible = np.inf, 0
    for angle in np.linspace(0.0, 2 * np.pi, 7)[:-1]:
        for speed in (0.0, 0.8, 1.4):
            heading = np.array([np.cos(angle), np.sin(angle)])
            p, v = -1.6 * heading[None], speed * heading[None]
            for _ in range(250):
                wanted = np.clip(-p * 100.0 + 50.0 * heading[None, ::-1], -a_max, a_max)  # at it, and across
                result = fil(p, wanted, v, step=tau)
                infeasible += result.infeasible
                u = result.command
                t = np.linspace(0.0, tau, 41)[1:, None]
                signed, _ = obstacles.distances(p + v * t + u * t * t / 2, 0.0)  # the 40 points at once
                least = min(least, float(signed.min()))
                p, v = p + v * tau + u * tau * tau / 2, v + u * tau
    assert least >= 0.3 + 0.05 - 1e-6, least
    assert least < 0.3 + 0.05 + 0.02  # pushed all the way to the margin
    assert infeasible == 0
