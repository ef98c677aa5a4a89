"""The closed loop: no collision in a short distributed run; collisions are detected when they occur."""

import numpy as np
import pytest

from curvetrack.curves import named_curve
from curvetrack.experiments.dmpc import run_dmpc, sample_positions
from curvetrack.mpc import IpoptBackend, OcpSettings
from curvetrack.scenario import validate
from curvetrack.sim.dmpc import DmpcConfig, simulate_dmpc


def test_short_distributed_run_has_no_collision_and_converges():
    scenario = validate({"kind": "dmpc", "seed": 3, "duration": 6.0, "curve": {"name": "quartic-big"},
                         "robots": {"count": 8, "start_box": [-3.0, 3.0, -3.0, 3.0]}})
    result = run_dmpc(scenario)
    m = result.metrics
    assert m["collisions"] == 0 and m["min_pair_distance"] > 0.6
    assert m["solver_failures"] == 0
    assert m["solves"] == 8 * 5 * 60
    assert result.W[-1] < 0.2 * result.W[0]
    assert result.position.shape == (61, 8, 2)


def test_collisions_are_counted_on_true_positions():
    """Without repulsion (eta3 = 0) two robots converging to one point of a circle collide."""
    curve = named_curve("circle")  # radius 2
    start = np.array([[1.5, 0.0], [2.5, 0.0]])  # inside and outside, pure convergence
    ocp = OcpSettings(eta3=0.0, theta_d=(1.0, 0.0))
    config = DmpcConfig(curve=curve, initial_positions=start, duration=1.0, ocp=ocp, mode="centralized")
    trace = simulate_dmpc(config, IpoptBackend())
    assert trace.min_pair_distance < 0.6
    assert trace.collision_pairs == [(0, 1)]
    # With repulsion (the default weights) the same start collides no more.
    config = DmpcConfig(curve=curve, initial_positions=start, duration=1.0, mode="centralized",
                        ocp=OcpSettings(theta_d=(1.0, 0.0)))
    assert simulate_dmpc(config, IpoptBackend()).collision_pairs == []


def test_initial_positions_are_seeded_and_separated():
    a = sample_positions(np.random.default_rng(4), 30, (-4, 4, -4, 6), 0.8)
    b = sample_positions(np.random.default_rng(4), 30, (-4, 4, -4, 6), 0.8)
    np.testing.assert_array_equal(a, b)
    d = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(30) * 99
    assert d.min() >= 0.8
    assert np.all((a[:, 0] > -4) & (a[:, 0] < 4) & (a[:, 1] > -4) & (a[:, 1] < 6))


def test_noise_power_in_decibels():
    for db, sigma in [(-23, 0.0708), (-18, 0.1259), (-13, 0.2239)]:
        scenario = validate({"kind": "dmpc", "curve": {"name": "circle"}, "noise": {"power_db": db}})
        assert scenario.noise.sigma == pytest.approx(sigma, abs=1e-4)


def test_noise_is_seeded_and_reaches_only_the_controller():
    base = {"kind": "dmpc", "seed": 2, "duration": 0.5, "curve": {"name": "quartic-big"},
            "robots": {"count": 4, "start_box": [-3.0, 3.0, -3.0, 3.0]}, "noise": {"power_db": -13.0}}
    first, second = run_dmpc(validate(base)), run_dmpc(validate(base))
    np.testing.assert_array_equal(first.position, second.position)
    clean = run_dmpc(validate({**base, "noise": {}}))
    np.testing.assert_array_equal(first.position[0], clean.position[0])
    assert not np.allclose(first.position[-1], clean.position[-1])


@pytest.mark.parametrize(
    "override",
    [
        {"mpc": {"apply": "z"}},
        {"mpc": {"admm_reset": "previous"}},
        {"mpc": {"exponential_form": "5.9"}},
        {"mpc": {"quadrature": "right", "avoidance": "set"}},
        {"mpc": {"convergence": "linear"}},
        {"simulation": {"integrator": "euler", "substeps": 1}},
        {"robots": {"count": 3, "positions": [[1.0, 0.0], [1.5, 0.5], [-1.0, 1.0]], "dynamics": "double"}},
    ],
    ids=lambda o: "-".join(f"{k}.{'.'.join(v)}" for k, v in o.items()),
)
def test_every_reading_option_runs(override):
    table = {"kind": "dmpc", "seed": 1, "duration": 0.5, "curve": {"name": "quartic-big"},
             "robots": {"count": 4, "start_box": [-3.0, 3.0, -3.0, 3.0]}}
    for key, value in override.items():
        table[key] = {**table.get(key, {}), **value}
    result = run_dmpc(validate(table))
    assert result.metrics["solver_failures"] == 0
    assert np.all(np.isfinite(result.position)) and np.all(np.abs(result.arrays["theta"]) <= 1.0)


def test_a_single_robot_writes_strict_json(tmp_path):
    import json

    result = run_dmpc(validate({"kind": "dmpc", "duration": 0.3, "curve": {"name": "circle"},
                                "robots": {"count": 1, "positions": [[3.0, 0.0]]}}))
    result.save(tmp_path, plots=True)
    metrics = json.loads((tmp_path / "metrics.json").read_text(), parse_constant=lambda c: pytest.fail(c))
    assert metrics["min_pair_distance"] is None and metrics["collisions"] == 0
    assert "min pair distance -" in result.summary()
