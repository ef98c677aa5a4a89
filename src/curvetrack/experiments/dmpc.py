"""Run a DMPC scenario: settings -> initial positions -> simulation -> :class:`RunResult`."""

from __future__ import annotations

from typing import Callable

import numpy as np

from curvetrack.curves.planar import curve_from_expression
from curvetrack.experiments.metrics import dmpc_metrics
from curvetrack.experiments.result import RunResult
from curvetrack.mpc.backends import make_backend
from curvetrack.mpc.costs import AvoidanceSettings
from curvetrack.mpc.problem import OcpSettings
from curvetrack.scenario.load import ScenarioError
from curvetrack.scenario.settings import DmpcScenario
from curvetrack.sim.dmpc import DmpcConfig, simulate_dmpc

__all__ = ["sample_positions", "build_config", "run_dmpc"]


def sample_positions(
    rng: np.random.Generator, count: int, box: tuple[float, float, float, float], min_separation: float, attempts: int = 200
) -> np.ndarray:
    """``count`` points uniform in ``box`` = (xmin, xmax, ymin, ymax[, zmin, zmax]), pairwise at
    least ``min_separation`` apart (sequential rejection sampling, seeded)."""
    low, high = np.asarray(box[0::2], dtype=float), np.asarray(box[1::2], dtype=float)
    dim = len(low)
    points = np.empty((count, dim))
    placed = 0
    for _ in range(attempts):
        candidates = rng.uniform(low, high, size=(max(4 * (count - placed), 16), dim))
        for candidate in candidates:
            if placed == 0 or np.min(np.sum((points[:placed] - candidate) ** 2, axis=1)) >= min_separation**2:
                points[placed] = candidate
                placed += 1
                if placed == count:
                    return points
    raise ScenarioError(
        f"robots.count: cannot place {count} robots {min_separation:g} m apart in the start box {list(box)}"
    )


def build_config(scenario: DmpcScenario) -> DmpcConfig:
    robots, mpc = scenario.robots, scenario.mpc
    rng = np.random.default_rng(scenario.seed)
    if robots.positions is not None:
        positions = np.asarray(robots.positions, dtype=float)
    else:
        positions = sample_positions(rng, robots.count, robots.start_box, robots.separation)
    avoidance = AvoidanceSettings(
        scheme=mpc.avoidance,
        zeta=mpc.zeta,
        eps_e=mpc.eps_e if mpc.eps_e is not None else 4 * robots.radius**2,
        eps_s=mpc.eps_s,
        radius=robots.radius,
        exponential_form=mpc.exponential_form,
    )
    ocp = OcpSettings(
        dt=mpc.dt,
        steps=mpc.steps,
        eta1=mpc.eta1,
        eta2=mpc.eta2,
        eta3=mpc.eta3,
        theta_d=tuple(mpc.theta_d),
        theta_max=mpc.theta_max,
        rho=mpc.rho,
        avoidance=avoidance,
        quadrature=mpc.quadrature,
    )
    return DmpcConfig(
        curve=curve_from_expression(scenario.curve.text, name=scenario.curve.name),
        initial_positions=positions,
        duration=scenario.duration,
        dynamics=robots.dynamics,
        kv=robots.kv,
        convergence=mpc.convergence,
        ocp=ocp,
        mode=mpc.mode,
        comm_range=robots.range,
        radius=robots.radius,
        admm_iterations=mpc.admm_iterations,
        apply=mpc.apply,
        admm_reset=mpc.admm_reset,
        noise_sigma=scenario.noise.sigma,
        integrator=scenario.simulation.integrator,
        substeps=scenario.simulation.substeps,
        seed=scenario.seed + 1_000_003,  # noise stream apart from the placement stream
    )


def run_dmpc(
    scenario: DmpcScenario,
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunResult:
    config = build_config(scenario)
    backend = make_backend(scenario.mpc.solver, max_iter=scenario.mpc.max_iter)
    trace = simulate_dmpc(config, backend, progress=progress, should_stop=should_stop)
    metrics = dmpc_metrics(trace, scenario.duration, scenario.mpc.solver, scenario.mpc.mode)
    resolved = scenario.model_dump(mode="json")
    resolved["resolved"] = {
        "curve_expr": scenario.curve.text,
        "initial_positions": config.initial_positions.tolist(),
        "eps_e": config.ocp.avoidance.eps_e,
        "noise_sigma_m": config.noise_sigma,
    }
    arrays = {
        "t": trace.t,
        "position": trace.position,
        "velocity": trace.velocity,
        "theta": trace.theta,
        "W": trace.W,
        "min_pair_distance": trace.min_pair_distance_t,
        "neighbour_count": trace.neighbour_counts,
    }
    solves = {
        "cycle": trace.solve_cycle,
        "robot": trace.solve_robot,
        "iteration": trace.solve_iteration,
        "time_s": trace.solve_time_s,
        "success": trace.solve_success,
    }
    return RunResult(scenario=resolved, metrics=metrics, arrays=arrays, solves=solves)
