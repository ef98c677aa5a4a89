"""The 3-D field compiled (fields/compiled.py) against the same formulas on arrays: bit for bit.

The formulas of (3.5)-(3.7), (3.11) and (3.15) are written once (fields/spatial.py,
fields/modulation.py); the cascade's loop evaluates them as generated C, the rest (and every
machine without a compiler) on arrays. Both must give the same bits, signed zeros included, or a
cascade's trajectory would depend on whether a compiler was there.
"""

from dataclasses import replace

import numpy as np
import pytest

from curvetrack.codegen import CompileError
from curvetrack.experiments.cascade import build_cascade_config
from curvetrack.fields import compiled as compiled_module
from curvetrack.fields.cascade import FieldSettings, ModulatedField
from curvetrack.scenario.load import load_scenario

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # non-finite inputs in the edge cases


def _field(scenario: str, *overrides: str) -> ModulatedField:
    return build_cascade_config(load_scenario(f"scenarios/{scenario}.toml", ["duration=0.1", *overrides])).guidance.field


def _pair(law: ModulatedField) -> tuple[ModulatedField, ModulatedField]:
    fast, arrays = replace(law, compiled=True, _kernels={}), replace(law, compiled=False, _kernels={})
    if fast._kernel() is None:
        pytest.skip("no C compiler")
    return fast, arrays


def _same(a, b) -> bool:
    """The same bits (NaN compared as NaN: its sign is not a result)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    both_nan = np.isnan(a) & np.isnan(b)
    return a.shape == b.shape and bool(np.all(both_nan | (a.view(np.int64) == b.view(np.int64))))


def _check(fast: ModulatedField, arrays: ModulatedField, positions: np.ndarray, t: float) -> None:
    one, other = fast.command(positions, t), arrays.command(positions, t)
    for name in ("velocity", "raw", "alpha"):
        assert _same(getattr(one, name), getattr(other, name)), name
    for name in ("mu", "lam", "varrho", "iota"):
        assert _same(getattr(one.modulation, name), getattr(other.modulation, name)), name
    np.testing.assert_array_equal(one.modulation.neighbours, other.modulation.neighbours)


def _crowds(rng, cases: int):
    """Random crowds: spread out and packed, on the plane z = 0 (ties in |alpha1|: Def. 3.7's
    index rule), with pairs at contact and exactly at the rule's thresholds."""
    for k in range(cases):
        n = int(rng.integers(1, 70))
        positions = rng.normal(size=(n, 3)) * rng.choice([0.4, 1.5, 4.0])
        if k % 3 == 0:
            positions[:, 2] = 0.0
        if k % 4 == 0 and n > 3:
            positions[1] = positions[0] + [1.3, 0.0, 0.0]  # 2 r~ + epsilon apart: the threshold of (3.8)
            positions[3] = positions[2] + [0.0, 1.2, 0.0]  # 2 r~ apart: contact in (3.9)
        if k % 5 == 0 and n > 1:
            positions[-1] = positions[-2]  # two robots at one point
        yield positions, float(rng.uniform(0.0, 120.0))


@pytest.mark.parametrize("scenario, overrides", [
    ("quad-8", ()), ("quad-4", ()), ("quad-8", ("robots.avoidance=false",)),
    ("quad-8", ('curve.alpha1="(x - 0.3*sin(0.2*t))**2 + y**2/2 - 4 + exp(-t)"', 'curve.alpha2="2*z - 0.1*x*y*cos(t) - 1"')),
    ("quad-obstacles", ()), ("quad-obstacles", ('obstacles.cascade="repulsion"',)),
])
def test_compiled_field_gives_the_bits_of_the_arrays(scenario, overrides):
    fast, arrays = _pair(_field(scenario, *overrides))
    rng = np.random.default_rng(len(scenario) + len(overrides))
    for positions, t in _crowds(rng, 60):
        _check(fast, arrays, positions, t)


def test_compiled_field_at_non_finite_and_far_positions():
    fast, arrays = _pair(_field("quad-8"))
    positions = np.array([[0.0, 0.0, 0.0], [np.nan, 0.0, 0.0], [1e200, -1e200, 3.0], [np.inf, 0.0, 0.0],
                          [0.2, 0.1, 0.0], [0.0, 0.0, -0.0]])
    for t in (0.0, 7.5):
        _check(fast, arrays, positions, t)
    _check(fast, arrays, np.zeros((0, 3)), 0.0)


def test_compiled_field_of_random_settings():
    """The constants are inputs of the compiled functions (no rebuild per setting)."""
    base = _field("quad-8")
    rng = np.random.default_rng(3)
    for _ in range(8):
        radius, epsilon = rng.uniform(0.1, 0.8), rng.uniform(0.01, 0.3)
        settings = FieldSettings(augmented_radius=radius, epsilon=epsilon, range=2 * radius + epsilon + rng.uniform(0.1, 2),
                                 v_max=rng.uniform(0.05, 2.0))
        fast, arrays = _pair(replace(base, settings=settings))
        for positions, t in _crowds(rng, 6):
            _check(fast, arrays, positions, t)


def test_without_a_compiler_the_field_runs_on_arrays(monkeypatch):
    law = _field("quad-8")
    positions = np.random.default_rng(0).normal(size=(20, 3))
    expected = replace(law, compiled=False, _kernels={}).command(positions, 3.0)

    def refuse(*args, **kwargs):
        raise CompileError("no compiler here")

    monkeypatch.setattr(compiled_module, "compile_library", refuse)
    fallback = replace(law, compiled=True, _kernels={})
    got = fallback.command(positions, 3.0)
    assert fallback._kernels == {"field": None}
    assert _same(got.velocity, expected.velocity) and _same(got.raw, expected.raw)


def test_a_curve_without_a_symbolic_form_runs_on_arrays():
    law = _field("quad-8")

    class Plain:  # a Curve3D that is not a CasADi function
        name = "plain"

        def evaluate(self, points, t):
            return law.curve.evaluate(points, t)

    plain = ModulatedField(Plain(), law.settings)
    positions = np.random.default_rng(1).normal(size=(12, 3))
    assert plain._kernel() is None
    assert _same(plain.command(positions, 2.0).velocity, law.command(positions, 2.0).velocity)
