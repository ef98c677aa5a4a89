"""Where the quadrotor cascade's loop time goes (issue 29, "64 quadrotors"), and its real-time factor.

    python benchmarks/cascade_breakdown.py                 # 8 and 64 vehicles, 30 s of quad-8 (about 1 minute)
    python benchmarks/cascade_breakdown.py --counts 64 --repeats 5
    python benchmarks/cascade_breakdown.py --docs          # also docs/_generated/cascade-breakdown.md

The bench's quadrotor family (``curvetrack.studies.bench.bench_quadrotors``: quad-8's settings and
disturbances, the vehicles at quad-8's density), the compiled engine. One warm-up run, then
``--repeats`` runs; each part's time is the median over the runs, timed by wrapping the loop's own
functions (nothing in the package is changed for it):

- field: the guidance's field (3.5) at the 10 Hz updates without its modulation (the surfaces'
  alphas and gradients, the terms, their combination and the saturation);
- modulation: the priority rules (3.11): finding the neighbour pairs, and the pairs' share of the
  compiled field's call (the same calls replayed with their pairs and without); on arrays (no
  compiler), ``fields.modulation.modulate``;
- references: the references, disturbance forces and estimates handed to the engine;
- controller and plant: the compiled engine's calls (ten controller periods of every vehicle per
  call), split by timing, on the same inputs, the same engine compiled for a vehicle_period
  whose controller is replaced by a constant hover command (the plant alone);
- contacts: the collision checks on every plant step (``sim.contacts``) and the obstacles';
- the rest: the loop's own bookkeeping (the wall time less the parts).

Then the field (with its modulation) and the contact check alone, on 20 calls recorded from the
loop, compiled and on arrays (the same formulas, what runs without a compiler).

The loop's wall time is the run's ``wall_time_s`` (what ``curvetrack bench`` reports); assembling the
trace after the loop (alpha and W at every sample) is timed apart.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections import defaultdict
from contextlib import contextmanager
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _pages import machine, published  # noqa: E402

PARTS = ("field", "modulation", "references", "controller", "plant", "contacts", "the rest")


_ACTIVE: set = set()  # the labels being timed: a call inside another of its label is not counted twice


@contextmanager
def wrapped(owner, name: str, totals: dict, label: str):
    """``owner.name`` timed into ``totals[label]`` for the block's duration."""
    original = getattr(owner, name)

    def timed(*args, **kwargs):
        if label in _ACTIVE:
            return original(*args, **kwargs)
        _ACTIVE.add(label)
        began = time.perf_counter()
        try:
            return original(*args, **kwargs)
        finally:
            totals[label] += time.perf_counter() - began
            _ACTIVE.discard(label)

    setattr(owner, name, timed)
    try:
        yield
    finally:
        setattr(owner, name, original)


def plant_only(controller, plant, rates):
    """vehicle_period with the controller replaced by a constant hover wrench: the plant alone."""
    import casadi as ca

    from curvetrack.sim.cascade import MEMORY_SIZE, REFERENCE_SIZE, STATE_SIZE

    steps = rates.plant_steps
    motion = plant.period_function(1.0 / rates.plant_rate, steps)
    x, memory = ca.SX.sym("x", STATE_SIZE), ca.SX.sym("mem", MEMORY_SIZE)
    ref, est, b = ca.SX.sym("ref", REFERENCE_SIZE), ca.SX.sym("est", 6), ca.SX.sym("b", 3 * (2 * steps + 1))
    params = controller.params
    hover = ca.vertcat(params.mass * params.gravity, 0, 0, 0, 0, 0)  # [T, T', T'', tau]
    x_next, positions, saturated, applied, finite = motion(x, hover, b)
    return ca.Function("vehicle_period", [x, memory, ref, est, b],
                       [x_next, memory, positions, saturated, applied, ca.SX(0), finite])


def measure(count: int, duration: float, repeats: int) -> dict:
    import numpy as np

    import curvetrack.fields.cascade as field_module
    import curvetrack.sim.cascade as cascade_module
    from curvetrack.experiments.cascade import build_cascade_config
    from curvetrack.fields.compiled import CompiledField
    import curvetrack.sim.contacts as contacts_module
    from curvetrack.sim.contacts import ContactLog, ObstacleLog
    from curvetrack.sim.engines import CompiledEngine, _CompiledKernel
    from curvetrack.studies.bench import _quad_scenario

    config = build_cascade_config(_quad_scenario("quad-8", count, duration))
    engine = CompiledEngine()
    cascade_module.simulate_cascade(config, engine)  # compiled, warm
    runs, calls, field_calls, contact_calls, command_calls = [], [], [], [], []
    for _ in range(repeats):
        totals: dict = defaultdict(float)
        recorded: list = []
        original_run = _CompiledKernel.run

        def engine_run(self, *args, _original=original_run, _totals=totals):
            if len(recorded) < 20:
                recorded.append((self, [np.array(a) for a in args]))
            began = time.perf_counter()
            try:
                return _original(self, *args)
            finally:
                _totals["engine"] += time.perf_counter() - began

        original_field = CompiledField.__call__

        def field_call(self, *args, _original=original_field, _totals=totals):
            if len(field_calls) < 20:
                field_calls.append((self, [a.copy() if isinstance(a, np.ndarray) else a for a in args]))
            began = time.perf_counter()
            try:
                return _original(self, *args)
            finally:
                _totals["field kernel"] += time.perf_counter() - began

        original_closest, original_command = contacts_module.block_closest, field_module.ModulatedField.command

        def closest_call(positions, contact, *rest, _original=original_closest):
            if len(contact_calls) < 20:
                contact_calls.append((np.copy(positions, order="K"), contact))  # in the engine's layout
            return _original(positions, contact, *rest)

        def command_call(self, positions, t, _original=original_command):
            if len(command_calls) < 20:
                command_calls.append((self, np.array(positions), t))
            return _original(self, positions, t)

        _CompiledKernel.run = engine_run
        CompiledField.__call__ = field_call
        contacts_module.block_closest, field_module.ModulatedField.command = closest_call, command_call
        try:
            with wrapped(field_module.ModulatedField, "command", totals, "field + modulation"), \
                 wrapped(field_module, "modulate", totals, "modulation"), \
                 wrapped(field_module, "directed_pairs", totals, "modulation"), \
                 wrapped(cascade_module._CascadeRun, "references", totals, "references"), \
                 wrapped(cascade_module._CascadeRun, "estimates", totals, "references"), \
                 wrapped(cascade_module._CascadeRun, "disturbances", totals, "references"), \
                 wrapped(type(config.disturbance), "at", totals, "references"), \
                 wrapped(ContactLog, "blocks", totals, "contacts"), \
                 wrapped(ObstacleLog, "blocks", totals, "contacts"), \
                 wrapped(cascade_module, "_trace", totals, "trace"):
                trace = cascade_module.simulate_cascade(config, engine)
        finally:
            _CompiledKernel.run = original_run
            CompiledField.__call__ = original_field
            contacts_module.block_closest, field_module.ModulatedField.command = original_closest, original_command
        totals["wall"] = trace.wall_time_s
        runs.append(dict(totals))
        calls = recorded
    # the plant alone on the recorded engine inputs, against the whole vehicle period
    kernel = calls[0][0]
    alone = engine.kernel(plant_only(config.controller, config.plant, config.rates), config.rates.plant_steps)
    whole_t, plant_t = [], []
    for _ in range(5):
        for target, times in ((kernel, whole_t), (alone, plant_t)):
            began = time.perf_counter()
            for _, args in calls:
                target.run(*[a.copy() for a in args])
            times.append(time.perf_counter() - began)
    plant_share = min(plant_t) / min(whole_t)
    # the compiled field's modulation: the same calls with their pairs and with none
    pairs_share = 0.0
    if field_calls:
        with_t, without_t = [], []
        none = np.empty(0, dtype=np.int64)
        for _ in range(5):
            for times, keep in ((with_t, True), (without_t, False)):
                began = time.perf_counter()
                for law, (positions, t, i, j, settings) in field_calls:
                    law(positions, t, i if keep else none, j if keep else none, settings)
                times.append(time.perf_counter() - began)
        pairs_share = max(0.0, 1 - min(without_t) / min(with_t))
    solo = _alone(contact_calls, command_calls)
    median = {key: statistics.median(r.get(key, 0.0) for r in runs) for key in runs[0]}
    modulation = median.get("modulation", 0.0) + median.get("field kernel", 0.0) * pairs_share
    parts = {
        "field": median["field + modulation"] - modulation,
        "modulation": modulation,
        "references": median["references"],
        "controller": median["engine"] * (1 - plant_share),
        "plant": median["engine"] * plant_share,
        "contacts": median["contacts"],
    }
    parts["the rest"] = median["wall"] - sum(parts.values())
    return {"count": count, "duration": duration, "wall": median["wall"], "parts": parts, "trace": median["trace"],
            "plant_share": plant_share, "pairs_share": pairs_share, "compiled_field": bool(field_calls), "alone": solo}


def _alone(contact_calls: list, command_calls: list) -> dict:
    """The field (with its modulation) and the contact check alone, on calls recorded from the
    loop, compiled and on arrays: microseconds per call, the best of five rounds."""
    from dataclasses import replace

    from curvetrack.sim.contacts import block_closest

    def best(call, items) -> float:
        rounds = []
        for _ in range(5):
            began = time.perf_counter()
            for item in items:
                call(*item)
            rounds.append(time.perf_counter() - began)
        return 1e6 * min(rounds) / max(len(items), 1)

    law = command_calls[0][0]
    arrays = replace(law, compiled=False, _kernels={})
    commands = [(positions, t) for _, positions, t in command_calls]
    return {"field compiled": best(law.command, commands), "field on arrays": best(arrays.command, commands),
            "contacts compiled": best(lambda p, c: block_closest(p, c), contact_calls),
            "contacts on arrays": best(lambda p, c: block_closest(p, c, compiled=False), contact_calls)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", type=int, nargs="+", default=[8, 64])
    parser.add_argument("--duration", type=float, default=30.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--docs", action="store_true", help="also write docs/_generated/cascade-breakdown.md")
    args = parser.parse_args()
    results = [measure(count, args.duration, args.repeats) for count in args.counts]
    with published("cascade-breakdown", args.docs):
        print(f"quad-8's cascade ({args.duration:g} s, its disturbances; the vehicles at quad-8's density), compiled "
              f"engine, median of {args.repeats} runs after a warm-up; {machine()}.\n")
        print("| part | " + " | ".join(f"{r['count']} vehicles: ms per simulated s (share)" for r in results) + " |")
        print("|---|" + "---|" * len(results))
        for part in PARTS:
            cells = [f"{1e3 * r['parts'][part] / r['duration']:.2f} ({100 * r['parts'][part] / r['wall']:.0f} %)"
                     for r in results]
            print(f"| {part} | " + " | ".join(cells) + " |")
        print("| **the loop** | " + " | ".join(f"**{1e3 * r['wall'] / r['duration']:.2f}** (real time × "
                                               f"{r['duration'] / r['wall']:.0f})" for r in results) + " |")
        print("| after the loop: the trace (alpha, W) | " + " | ".join(
            f"{1e3 * r['trace'] / r['duration']:.2f}" for r in results) + " |")
        print("\nController and plant share one compiled call; the plant's share of it "
              + ", ".join(f"{100 * r['plant_share']:.0f} % ({r['count']} vehicles)" for r in results)
              + " is measured by the same engine compiled for the plant alone, on the same inputs.")
        if all(r["compiled_field"] for r in results):
            print("The field and its modulation are one compiled call too (fields/compiled.py); the modulation's "
                  "share is finding the neighbour pairs plus the call's share spent on them, "
                  + ", ".join(f"{100 * r['pairs_share']:.0f} % ({r['count']} vehicles)" for r in results)
                  + ", measured by the same calls on the same inputs with the pairs and without.")
        print("\nAlone, on 20 calls recorded from the loop (µs per call, compiled against the same formulas on "
              "arrays): " + "; ".join(
                  f"{r['count']} vehicles: the field and its modulation {r['alone']['field compiled']:.0f} against "
                  f"{r['alone']['field on arrays']:.0f} per update, the contact check {r['alone']['contacts compiled']:.0f}"
                  f" against {r['alone']['contacts on arrays']:.0f} per field period" for r in results) + ".")


if __name__ == "__main__":
    main()
