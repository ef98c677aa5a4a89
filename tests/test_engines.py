"""The cascade written once: the controller's period (law, fallback, update), the two engines that
evaluate it with the plant, and the whole loop against an independent step-by-step NumPy simulation."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy_quadrotor
import pytest

from curvetrack.codegen import Mapped
from curvetrack.controllers.backstepping import (
    GAINS_5_4,
    ControllerState,
    IntegralBackstepping,
    ReferenceJet,
)
from curvetrack.dynamics.disturbance import ForceDisturbance, ForcePulse
from curvetrack.dynamics.quadrotor import (
    QuadrotorParams,
    hover_state,
    rotation_from_euler,
)
from curvetrack.experiments.cascade import build_cascade_config, build_tracking_config
from curvetrack.scenario.load import load_scenario
from curvetrack.sim.cascade import simulate_cascade
from curvetrack.sim.engines import CompiledEngine, MappedEngine, make_engine

DISTURBANCE = ForceDisturbance([ForcePulse("x", "sin", 4.0, 1.0, 0.0, 1.0), ForcePulse("z", "constant", 2.0, 0.0, 0.0, 0.3)])


def _config(path, reading, duration=2.0):
    settings = load_scenario(path, [f"duration={duration}", f'controller.acceleration="{reading}"'])
    build = build_cascade_config if settings.kind == "cascade" else build_tracking_config
    return dataclasses.replace(build(settings), disturbance=DISTURBANCE)


def _random_vehicles(rng, n):
    state = hover_state(rng.normal(0, 1, (n, 3)))
    state.rotation = rotation_from_euler(*rng.uniform(-0.6, 0.6, (2, n)), rng.uniform(-3.1, 3.1, n))
    state.velocity, state.omega = rng.normal(0, 1, (n, 3)), rng.normal(0, 1, (n, 3))
    memory = ControllerState(rng.normal(0, 0.2, (n, 3)), rng.normal(0, 0.2, n), rng.uniform(10, 40, n),
                             rng.normal(0, 5, n))
    return state, memory, ReferenceJet(*rng.normal(0, 1, (5, n, 3)), *rng.normal(0, 1, (3, n)))


@pytest.mark.parametrize("robust,anti_windup", [(True, True), (False, False)])
def test_the_control_period_is_the_law_then_the_update(robust, anti_windup):
    """control_period: the law with the vehicle's xi'', xi''' = model + est, then X += z1 dt,
    X_psi += z4 dt, T += T' dt + T'' dt^2 / 2 kept inside Table 5.2 with T' zeroed at a limit."""
    rng = np.random.default_rng(7)
    controller = IntegralBackstepping(GAINS_5_4.replace(robust=robust, anti_windup=anti_windup), QuadrotorParams())
    n, dt = 40, 0.01
    state, memory, jet = _random_vehicles(rng, n)
    memory.thrust[:4] = [0.02, 47.9, 30.0, 0.011]  # some next to the Table 5.2 limits
    memory.thrust_rate[:4] = [-20.0, 30.0, 0.0, 0.0]
    est = rng.normal(0, 1, (n, 6))
    expected = controller.compute(state, jet, memory, controller.model_acceleration(state, memory) + est[:, :3],
                                  controller.model_jerk(state, memory) + est[:, 3:])
    u, following, fallback = Mapped(controller.period_function(dt))(state.pack(), jet.rows(), memory.pack(), est)
    np.testing.assert_allclose(u[:, 0], memory.thrust)
    np.testing.assert_allclose(u[:, 1], memory.thrust_rate)
    np.testing.assert_allclose(u[:, 2], expected.thrust_acceleration, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(u[:, 3:6], expected.torque, rtol=1e-10, atol=1e-9)
    low, high = controller.params.thrust_limits
    thrust = memory.thrust + memory.thrust_rate * dt + 0.5 * expected.thrust_acceleration * dt**2
    clipped = np.clip(thrust, low, high)
    rate = np.where(clipped != thrust, 0.0, memory.thrust_rate + expected.thrust_acceleration * dt)
    np.testing.assert_allclose(following[:, 0:3], memory.x_xi + expected.z1 * dt, atol=1e-12)
    np.testing.assert_allclose(following[:, 3], memory.x_psi + expected.z4 * dt, atol=1e-12)
    np.testing.assert_allclose(following[:, 4], clipped, atol=1e-9)
    np.testing.assert_allclose(following[:, 5], rate, atol=1e-7)
    assert np.any(clipped != thrust) and not fallback.any()  # a limit is exercised; nothing fell back
    assert np.any(np.abs(expected.torque[:, 2]) >= controller.params.torque_limits[2])  # the yaw clip too


def test_a_non_finite_control_falls_back_to_zero_torque_and_a_held_thrust():
    rng = np.random.default_rng(3)
    controller = IntegralBackstepping(GAINS_5_4, QuadrotorParams())
    state, memory, jet = _random_vehicles(rng, 3)
    state.omega[1] = np.nan  # the law is not finite for vehicle 1
    u, following, fallback = Mapped(controller.period_function(0.01))(state.pack(), jet.rows(), memory.pack(),
                                                                      np.zeros(6))
    assert fallback[:, 0].tolist() == [0.0, 1.0, 0.0]
    np.testing.assert_array_equal(u[1], [memory.thrust[1], 0.0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(following[1, :4], np.concatenate([memory.x_xi[1], [memory.x_psi[1]]]))
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(following))


@pytest.mark.parametrize("path,reading", [("scenarios/quad-4.toml", "measured"), ("scenarios/quad-4.toml", "model"),
                                          ("scenarios/quad-figure-eight.toml", "measured")])
def test_the_compiled_engine_equals_the_mapped_engine(path, reading):
    """The generated C (one call per field period, OpenMP over vehicles) and CasADi's virtual
    machine (one mapped call per controller period) evaluate the same function."""
    config = _config(path, reading)
    compiled, mapped = simulate_cascade(config, CompiledEngine()), simulate_cascade(config, MappedEngine())
    assert (compiled.engine, mapped.engine) == ("compiled", "mapped")
    for key in ("t", "position", "velocity", "euler", "reference_position", "reference_yaw", "min_pair_distance"):
        np.testing.assert_allclose(getattr(compiled, key), getattr(mapped, key), atol=1e-9, err_msg=key)
    np.testing.assert_allclose(compiled.thrust, mapped.thrust, atol=1e-8)
    np.testing.assert_allclose(compiled.torque, mapped.torque, atol=1e-8)
    np.testing.assert_array_equal(compiled.rotor_saturated, mapped.rotor_saturated)
    assert compiled.collision_pairs == mapped.collision_pairs and compiled.rotor_saturated.sum() > 0
    if compiled.W is not None:
        np.testing.assert_allclose(compiled.W, mapped.W, atol=1e-9)


def _numpy_loop(config):
    """The cascade stepped in NumPy with the tests' own plant: per controller period the law
    (IntegralBackstepping.compute) with (b, b')/m added to the model's xi'', xi''' ("measured"),
    the controller's update written out here, and the plant's ten RK4 steps one by one."""
    controller, rates, disturbance = config.controller, config.rates, config.disturbance
    params, mass = config.plant.params, controller.params.mass
    dt, dt_plant, steps = 1.0 / rates.controller_rate, 1.0 / rates.plant_rate, rates.plant_steps
    state = hover_state(config.initial_positions, config.initial_yaw)
    memory = controller.initial_state(state.count)
    low, high = controller.params.thrust_limits
    positions = [state.position.copy()]
    for k in range(config.periods):
        t = k * dt
        if k % rates.field_periods == 0:
            config.guidance.update(t, state)
        out = controller.compute(state, config.guidance.reference(t), memory,
                                 controller.model_acceleration(state, memory) + disturbance(t) / mass,
                                 controller.model_jerk(state, memory) + disturbance.rate(t) / mass)
        assert np.all(np.isfinite(out.torque))
        state, _, _, _ = numpy_quadrotor.period(params, state, memory.thrust, memory.thrust_rate, out.thrust_acceleration,
                                                out.torque, disturbance, t, dt_plant, steps)
        thrust = memory.thrust + memory.thrust_rate * dt + 0.5 * out.thrust_acceleration * dt**2
        clipped = np.clip(thrust, low, high)
        memory = ControllerState(memory.x_xi + out.z1 * dt, memory.x_psi + out.z4 * dt, clipped,
                                 np.where(clipped != thrust, 0.0, memory.thrust_rate + out.thrust_acceleration * dt))
        positions.append(state.position.copy())
    return np.array(positions)


def test_the_loop_equals_a_step_by_step_numpy_simulation():
    """Four quadrotors, 2 s of quad-4 with disturbances: the one loop on the compiled engine against
    the NumPy plant of the tests stepped plant step by plant step."""
    config = _config("scenarios/quad-4.toml", "measured")
    trace = simulate_cascade(config, CompiledEngine())
    reference = _numpy_loop(_config("scenarios/quad-4.toml", "measured"))  # a fresh guidance
    np.testing.assert_allclose(trace.position, reference, atol=1e-8)


def test_engines_by_name():
    assert make_engine("compiled").name == "compiled" and make_engine("mapped").name == "mapped"
    with pytest.raises(ValueError, match="unknown engine"):
        make_engine("gpu")


def test_one_compiled_call_runs_a_field_period_for_many_vehicles_and_threads_agree():
    """64 vehicles: OpenMP over vehicles (two threads) gives the same result as one thread."""
    settings = load_scenario("scenarios/quad-8.toml", ["duration=0.5", "robots.positions=[]", "robots.count=64",
                                                       "robots.start_box=[-9.0, 9.0, -9.0, 9.0, 0.5, 1.5]",
                                                       "robots.min_separation=0.8"])
    config = build_cascade_config(settings)
    one, two = simulate_cascade(config, CompiledEngine(threads=1)), simulate_cascade(config, CompiledEngine(threads=2))
    np.testing.assert_array_equal(one.position, two.position)
    assert one.position.shape == (51, 64, 3)


def test_the_build_for_this_processor_rounds_as_the_portable_build(tmp_path, monkeypatch):
    """-march=native with no fused multiply-add: bit for bit the portable build's cascade; both
    cached under their own keys; a compiler that refuses -march=native gives the portable build."""
    import curvetrack.codegen as codegen

    monkeypatch.setenv("CURVETRACK_CACHE", str(tmp_path / "cache"))
    config = _config("scenarios/quad-4.toml", "model", duration=0.3)
    host = simulate_cascade(config, CompiledEngine(threads=1))
    monkeypatch.setenv("CURVETRACK_PORTABLE", "1")
    portable = simulate_cascade(config, CompiledEngine(threads=1))
    np.testing.assert_array_equal(host.position, portable.position)
    np.testing.assert_array_equal(host.thrust, portable.thrust)
    assert len(list((tmp_path / "cache").glob("cascade_*.so"))) == 2
    monkeypatch.delenv("CURVETRACK_PORTABLE")
    monkeypatch.setattr(codegen, "HOST_FLAGS", ("-fno-such-option-anywhere",))
    refused = simulate_cascade(config, CompiledEngine(threads=1))
    assert refused.engine == "compiled"
    np.testing.assert_array_equal(refused.position, portable.position)


def test_a_missing_c_source_falls_back_to_the_mapped_engine(tmp_path, monkeypatch):
    """An install without a C source (or an unreadable one) is a CompileError like a missing
    compiler: the cascade warns and runs mapped, with the same result."""
    import curvetrack.sim.engines as engines

    monkeypatch.setattr(engines, "_DRIVER", tmp_path / "missing.c")
    monkeypatch.setenv("CURVETRACK_CACHE", str(tmp_path / "cache"))
    config = _config("scenarios/quad-4.toml", "model", duration=0.3)
    with pytest.warns(RuntimeWarning, match="cannot read the C source"):
        trace = simulate_cascade(config)
    assert trace.engine == "mapped"
    np.testing.assert_allclose(trace.position, simulate_cascade(config, MappedEngine()).position)


def test_mapped_buffers_equal_casadi_calls():
    """Mapped evaluates through CasADi's in-place buffers: the same values as CasADi's own call,
    with per-robot rows and shared vectors, several and sparse outputs, repeated counts, and the
    results not overwritten by the next call."""
    import casadi as ca

    x, p = ca.SX.sym("x", 3), ca.SX.sym("p", 2)
    sparse = ca.SX(3, 1)
    sparse[1] = x[0] * p[1]
    function = ca.Function("f", [x, p], [ca.vertcat(ca.sin(x[0]) * p[0], x[1] / x[2]), sparse, ca.sumsqr(x)])
    mapped = Mapped(function)
    rng = np.random.default_rng(0)
    for count in (1, 7, 64, 7):
        rows, shared = rng.normal(size=(count, 3)), rng.normal(size=2)
        first = mapped(rows, shared)
        again = mapped(rows + 1.0, np.tile(shared, (count, 1)))  # a second call must not change the first results
        for values, result in ((rows, first), (rows + 1.0, again)):
            expected = [[np.asarray(o, dtype=float).ravel() for o in function(r, shared)] for r in values]
            for k in range(3):
                np.testing.assert_array_equal(result[k], np.array([e[k] for e in expected]).reshape(count, -1))
        assert [a.shape for a in first] == [(count, 2), (count, 3), (count, 1)]
        # laid out as CasADi's matrices come (np.asarray(DM).T): reductions over them round the same
        assert all(a.flags.f_contiguous for a in first)
    for count in (Mapped.CHUNK, Mapped.CHUNK + 1, 3 * Mapped.CHUNK - 5):  # in chunks, the last one padded
        rows, shared = rng.normal(size=(count, 3)), rng.normal(size=2)
        whole = mapped(rows, shared)
        np.testing.assert_array_equal(whole[0][:, 1], rows[:, 1] / rows[:, 2])
        np.testing.assert_array_equal(whole[1][:, 1], rows[:, 0] * shared[1])
        assert [a.shape for a in whole] == [(count, 2), (count, 3), (count, 1)]
        assert all(a.flags.f_contiguous for a in whole)
    for count in range(1, 2 * Mapped.KEEP):  # many counts: the oldest maps go, the values stay right
        rows = rng.normal(size=(count, 3))
        np.testing.assert_allclose(mapped(rows, np.ones(2))[2][:, 0], np.sum(rows**2, axis=1), rtol=1e-14)
    assert len(mapped._maps) <= Mapped.KEEP


def test_pairs_within_every_pair_and_the_tree_agree():
    from curvetrack.starts import DENSE_PAIRS, pairs_within

    rng = np.random.default_rng(1)
    for count in (0, 1, 2, DENSE_PAIRS, DENSE_PAIRS + 1, 200):
        for _ in range(5):
            points = rng.uniform(-3, 3, (count, 3))
            distance = rng.uniform(0.2, 2.0)
            found = {tuple(p) for p in pairs_within(points, distance).tolist()}
            gaps = np.linalg.norm(points[:, None] - points[None], axis=-1)
            expected = {(i, j) for i in range(count) for j in range(i + 1, count) if gaps[i, j] <= distance}
            assert found == expected


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_vehicle_lost_inside_a_field_period_stops_every_vehicle_there():
    """Each vehicle runs its ten periods on its own in the compiled engine; when one's state
    overflows in period 4, the batch is the mapped engine's (which stops every vehicle there): the
    periods done, the lost vehicle, the counts and every record up to that period."""
    from curvetrack.sim.cascade import _CascadeRun

    config = _config("scenarios/quad-4.toml", "measured")
    runs = {name: _CascadeRun(config, engine) for name, engine in
            (("compiled", CompiledEngine()), ("one thread", CompiledEngine(threads=1)), ("mapped", MappedEngine()))}
    for run in runs.values():
        run.x[2, 0], run.x[2, 3] = 1.79e308, 2e307  # x overflows in the 39th plant step
        assert not run.field_period(0, 10)
    reference = runs["mapped"]
    assert reference.diverged == (2,) and 0.02 < reference.diverged_at < 0.09
    for name, run in runs.items():
        assert (run.diverged, run.diverged_at) == (reference.diverged, reference.diverged_at), name
        np.testing.assert_array_equal(run.saturated, reference.saturated)
        assert run.controller_fallbacks == reference.controller_fallbacks > 0
        for key in ("t", "x", "applied"):
            np.testing.assert_allclose(run.chunks[0][key], reference.chunks[0][key], rtol=1e-12, atol=1e-9,
                                       err_msg=f"{name}: {key}")
    assert runs["compiled"].chunks[0]["x"].tobytes() == runs["one thread"].chunks[0]["x"].tobytes()
