"""How the cascade's inner loops are evaluated: one interface, two engines (like solver backends).

The cascade's work per controller period and vehicle is one symbolic function,
``vehicle_period`` (built in :func:`curvetrack.sim.cascade.vehicle_period` from the controller's
and the plant's own functions). An engine evaluates it for N vehicles over K consecutive
periods (a guidance period) and returns what the loop records:

- :class:`CompiledEngine` (``"compiled"``, the default): the function's generated C and a small
  driver (``engine_periods.c``) compiled once and cached; vehicles shared among OpenMP threads.
- :class:`MappedEngine` (``"mapped"``): the same function mapped over the vehicles and run by
  CasADi's virtual machine, one call per controller period; needs no compiler.

Both evaluate the same expressions, so they agree to round-off (tested).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import casadi as ca
import numpy as np

from curvetrack.codegen import Mapped, compile_library, default_threads, threads_for

__all__ = ["PeriodBatch", "CascadeKernel", "CascadeEngine", "CompiledEngine", "MappedEngine", "ENGINES", "make_engine",
           "HostPlant", "HostPlantEngine"]

_DRIVER = Path(__file__).with_name("engine_periods.c")


@dataclass(frozen=True)
class PeriodBatch:
    """What K controller periods of N vehicles produced (``periods`` <= K were done)."""

    periods: int
    start_states: np.ndarray  # (k, N, nx) at each period's start
    applied: np.ndarray  # (k, N, 4) thrust and torque at each period's first plant step
    positions: np.ndarray  # (k, steps, N, 3) after each plant step
    saturated: np.ndarray  # (N,) plant steps with a rotor at a limit, over these periods
    fallbacks: int  # vehicle-periods whose control was not finite
    finite: np.ndarray  # (N,) bool: False for a vehicle whose state became non-finite (the last period)

    @property
    def diverged(self) -> bool:
        return not bool(np.all(self.finite))


class CascadeKernel(Protocol):
    def run(self, x: np.ndarray, memory: np.ndarray, references: np.ndarray, estimates: np.ndarray,
            forces: np.ndarray) -> PeriodBatch:
        """Advance ``x`` (N, nx) and ``memory`` (N, nm) in place over K periods: ``references``
        (K, N, nr), ``estimates`` (K, ne) and ``forces`` (K, nb) shared by the vehicles. Stops after
        a period in which a state became non-finite."""


class CascadeEngine(Protocol):
    name: str

    def kernel(self, function: ca.Function, steps: int) -> CascadeKernel:
        """Prepare ``function`` (vehicle_period, ``steps`` plant steps per period) for running;
        :class:`~curvetrack.codegen.CompileError` if this engine cannot."""


def _sizes(function: ca.Function) -> tuple[int, ...]:
    return tuple(function.size1_in(i) for i in range(5)) + (function.size1_out(4),)


@dataclass
class _MappedKernel:
    function: Mapped
    steps: int

    def run(self, x, memory, references, estimates, forces) -> PeriodBatch:
        count, periods = x.shape[0], references.shape[0]
        starts, applied, positions = [], [], []
        saturated, fallbacks, finite = np.zeros(count, dtype=np.int64), 0, np.ones(count, dtype=bool)
        for k in range(periods):
            starts.append(x.copy())
            x_next, memory_next, steps, at_limit, wrench, fallback, ok = self.function(
                x, memory, references[k], estimates[k], forces[k])
            x[:], memory[:] = x_next, memory_next
            positions.append(steps.reshape(count, self.steps, 3).transpose(1, 0, 2))
            applied.append(wrench)
            saturated += np.rint(at_limit[:, 0]).astype(np.int64)
            fallbacks += int(np.count_nonzero(fallback[:, 0] > 0.5))
            finite = ok[:, 0] > 0.5
            if not finite.all():
                break
        done = len(starts)
        return PeriodBatch(done, np.array(starts).reshape(done, count, -1), np.array(applied).reshape(done, count, -1),
                           np.array(positions).reshape(done, self.steps, count, 3), saturated, fallbacks, finite)


@dataclass(frozen=True)
class MappedEngine:
    """vehicle_period mapped over the vehicles, one CasADi call per controller period (no compiler)."""

    name: str = "mapped"

    def kernel(self, function: ca.Function, steps: int) -> CascadeKernel:
        return _MappedKernel(Mapped(function), steps)


@dataclass
class _CompiledKernel:
    library: ctypes.CDLL
    sizes: tuple[int, ...]
    steps: int
    threads: int

    def run(self, x, memory, references, estimates, forces) -> PeriodBatch:
        count, periods = x.shape[0], references.shape[0]
        nx, nm, nr, ne, nb, na = self.sizes
        references = np.ascontiguousarray(references, dtype=float)
        estimates = np.ascontiguousarray(estimates, dtype=float)
        forces = np.ascontiguousarray(forces, dtype=float)
        if references.shape[1:] != (count, nr) or estimates.shape != (periods, ne) or forces.shape != (periods, nb):
            raise ValueError("run: references (K, N, nr), estimates (K, ne) and forces (K, nb) expected")
        threads = threads_for(self.threads)
        sizes = np.array([nx, nm, nr, ne, nb, na, self.steps, threads], dtype=np.int32)
        start, applied = np.empty((periods, count, nx)), np.empty((periods, count, na))
        positions = np.empty((periods, count, self.steps, 3))
        saturated, counters, finite = np.zeros(count, dtype=np.int64), np.zeros(1, dtype=np.int64), np.ones(count)
        done = self.library.ct_run_periods(
            count, periods, *(a.ctypes.data for a in (sizes, x, memory, references, estimates, forces, start, applied,
                                                      positions, saturated, counters, finite)))
        if done < 0:
            raise MemoryError("ct_run_periods: out of memory")
        return PeriodBatch(done, start[:done], applied[:done], positions[:done].transpose(0, 2, 1, 3), saturated,
                           int(counters[0]), finite > 0.5)


@dataclass
class CompiledEngine:
    """vehicle_period as generated C, compiled once per model and cached, K periods per call.

    ``threads``: OpenMP threads sharing the vehicles at most ($CURVETRACK_THREADS, else min(2,
    cores)), no more per call than the cores other processes leave free
    (:func:`~curvetrack.codegen.threads_for`)."""

    threads: int = field(default_factory=default_threads)
    name: str = "compiled"

    def kernel(self, function: ca.Function, steps: int) -> CascadeKernel:
        if function.name() != "vehicle_period":
            raise ValueError("the compiled engine runs a function named 'vehicle_period'")
        library = ctypes.CDLL(str(compile_library("cascade", [function], (_DRIVER,))))
        library.ct_run_periods.argtypes = [ctypes.c_int, ctypes.c_int] + [ctypes.c_void_p] * 12
        return _CompiledKernel(library, _sizes(function), steps, self.threads)


class HostPlant(Protocol):
    """A vehicle simulated elsewhere (rotorpy's multirotor, a hardware-in-the-loop rig) that the
    cascade's loop can fly (:class:`HostPlantEngine`)."""

    def step(self, states: np.ndarray, thrust: np.ndarray, torque: np.ndarray, dt: float) -> np.ndarray:
        """The states (N, 18) after ``dt`` [s] from ``states`` (N, 18) — position, velocity, R
        (body to world, row-major), body rates — with the collective ``thrust`` (N,) [N] and body
        ``torque`` (N, 3) [N m] held: the host's own rotor limits, motors and integration."""


@dataclass
class _HostKernel:
    plant: HostPlant
    control: Mapped  # the controller's period function (IntegralBackstepping.period_function)
    steps: int
    dt: float  # the plant step [s]
    thrust_limits: tuple[float, float]

    def run(self, x, memory, references, estimates, forces) -> PeriodBatch:
        count, periods = x.shape[0], references.shape[0]
        starts, applied, positions, fallbacks = [], [], [], 0
        finite = np.ones(count, dtype=bool)
        low, high = self.thrust_limits
        for k in range(periods):
            starts.append(x.copy())
            u, memory_next, fallback = self.control(x, references[k], memory, estimates[k])
            memory[:] = memory_next
            fallbacks += int(np.count_nonzero(fallback[:, 0] > 0.5))
            steps = []
            for j in range(self.steps):
                s = j * self.dt
                thrust = np.clip(u[:, 0] + u[:, 1] * s + 0.5 * u[:, 2] * s * s, low, high)
                if j == 0:
                    applied.append(np.column_stack([thrust, u[:, 3:6]]))
                x[:] = self.plant.step(x.copy(), thrust, u[:, 3:6].copy(), self.dt)
                steps.append(x[:, 0:3].copy())
            positions.append(np.array(steps))
            finite = np.all(np.isfinite(x[:, 0:15]), axis=1)
            if not finite.all():
                break
        done = len(starts)
        return PeriodBatch(done, np.array(starts).reshape(done, count, -1), np.array(applied).reshape(done, count, -1),
                           np.array(positions).reshape(done, self.steps, count, 3), np.zeros(count, dtype=np.int64),
                           fallbacks, finite)


@dataclass
class HostPlantEngine:
    """The cascade's loop (:func:`~curvetrack.sim.cascade.simulate_cascade`) flying vehicles
    simulated by ``plant`` (a :class:`HostPlant`) instead of curvetrack's: at every controller
    period the backstepping controller's own period function (mapped over the vehicles), then
    the thrust T + T' s + T'' s^2 / 2 (Table 5.2's limits) and the torques held over each plant
    step of the host. The external forces of the scenario's ``[[disturbance]]`` are the host's
    business (not applied); the host's rotor limits are not counted."""

    plant: HostPlant
    controller: object  # curvetrack.controllers.backstepping.IntegralBackstepping
    rates: object  # curvetrack.sim.cascade.LoopRates
    name: str = "host"

    def kernel(self, function: ca.Function, steps: int) -> CascadeKernel:
        control = Mapped(self.controller.period_function(1.0 / self.rates.controller_rate))
        return _HostKernel(self.plant, control, steps, 1.0 / self.rates.plant_rate,
                           tuple(self.controller.params.thrust_limits))


ENGINES = {"compiled": CompiledEngine, "mapped": MappedEngine}


def make_engine(name: str, **options) -> CascadeEngine:
    if name not in ENGINES:
        raise ValueError(f"unknown engine {name!r} (known: {', '.join(ENGINES)})")
    return ENGINES[name](**options)
