"""The ``curvetrack`` command line.

Invalid input exits with status 2 and one line on stderr naming the key and the rule; nothing
is written then.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from curvetrack.codegen import CompileError
from curvetrack.scenario.load import ScenarioError

app = typer.Typer(
    help="Multi-robot curve tracking with collision avoidance: run the dissertation's experiments and your own.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
example_app = typer.Typer(help="The dissertation's worked examples.", no_args_is_help=True)
app.add_typer(example_app, name="example")

DEMO_OUT = Path("runs/demo")


def _fail(message: str) -> None:
    typer.echo(f"curvetrack: error: {message}", err=True)
    raise typer.Exit(code=2)


class _Progress:
    """A rich progress bar when stderr is a terminal; silent otherwise."""

    def __init__(self, label: str, enabled: bool | None = None):
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.label = label
        self._bar = None
        self._task = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                TextColumn("{task.completed}/{task.total}"),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=Console(stderr=True),
            )
            self._bar.__enter__()
        return self

    def __call__(self, done: int, total: int) -> None:
        if self._bar is None:
            return
        if self._task is None:
            self._task = self._bar.add_task(self.label, total=total)
        self._bar.update(self._task, completed=done)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


class _StopOnInterrupt:
    """First Ctrl-C: finish the current MPC cycle, then stop and save; second: stop at once.

    A flag, not an exception, because Ipopt swallows an exception raised inside a solve.
    """

    def __init__(self):
        self.requested = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, signum, frame):
        import signal

        if self.requested:
            signal.signal(signal.SIGINT, self._previous or signal.default_int_handler)
            raise KeyboardInterrupt
        self.requested = True

    def __call__(self) -> bool:
        return self.requested

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


def _run_scenario(scenario, out: Path, plots: bool, label: str):
    from curvetrack.experiments.kind import experiment_for
    from curvetrack.experiments.runner import run_scenario

    experiment_for(scenario.kind).preflight(scenario)  # e.g. the fast solver without a compiler: before anything is written
    with _Progress(label) as progress, _StopOnInterrupt() as stop:
        out.mkdir(parents=True, exist_ok=True)  # after validation; from here Ctrl-C saves what is done
        result = run_scenario(scenario, progress=progress, should_stop=stop)
    result.save(out, plots=plots)
    if result.metrics.get("interrupted"):
        typer.echo(f"interrupted at t = {result.metrics['duration']:g} s; the finished cycles are saved in {out}/", err=True)
        raise typer.Exit(code=130)
    return result


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="Scenario file (TOML), e.g. scenarios/dmpc-distributed-small.toml or scenarios/quad-4.toml."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory [default: runs/<scenario name>]."),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Draw the figures."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output directory."),
) -> None:
    """Run one scenario; write metrics.json, trajectory.npz and the plots into --out."""
    from curvetrack.scenario.load import load_scenario

    try:
        settings = load_scenario(scenario, set_)
        out_dir = out or Path("runs") / scenario.stem
        result = _run_scenario(settings, out_dir, plots, scenario.stem)
    except (ScenarioError, CompileError) as error:
        _fail(str(error))
    if quiet:
        typer.echo(str(out_dir))
    else:
        typer.echo(result.summary())
        typer.echo(f"wrote {out_dir}/ (metrics.json, trajectory.npz{', plots' if plots else ''})")


@app.command()
def demo(
    out: Path = typer.Option(DEMO_OUT, "--out", "-o", help="Output directory."),
) -> None:
    """The 12-robot distributed DMPC on the small quartic curve (Sec. 5.2), 40 s."""
    from curvetrack.curves.library import NAMED_CURVES
    from curvetrack.scenario.settings import DmpcScenario

    # The same settings as scenarios/dmpc-distributed-small.toml (a test keeps them equal).
    settings = DmpcScenario.model_validate(
        {"kind": "dmpc", "name": "demo", "seed": 1, "duration": 40.0, "curve": {"expr": NAMED_CURVES["quartic-small"]}}
    )
    typer.echo("curvetrack demo: 12 robots, distributed MPC (ADMM, 5 iterations), small quartic curve, 40 s")
    result = _run_scenario(settings, out, True, "demo")
    typer.echo(result.summary())
    typer.echo(f"wrote {out}/: metrics.json, trajectory.npz, trajectories.png, W.png, solve_time.png, theta.png")


@app.command()
def sweep(
    sweep_file: Path = typer.Argument(..., help="Sweep file (TOML), e.g. sweeps/fig5-12.toml or sweeps/quad-figure-eight-starts.toml."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output directory [default: runs/<sweep name>]."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of an existing dask scheduler."),
    workers: int = typer.Option(2, "--workers", min=1, help="Worker processes of the local cluster."),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE in every trial's scenario; repeatable."),
    trials: Optional[int] = typer.Option(None, "--trials", min=1, help="Cap the trials per configuration."),
) -> None:
    """Monte Carlo study of any scenario kind (DMPC, cascade, tracking) on dask.distributed; resumable: finished trials are kept and skipped.

    Writes results.csv (a row per trial), collisions.csv (a row per configuration: collisions, and lost vehicles for quadrotors) and box plots. Exit status 1 if a trial failed (it is not stored, so the next run retries it).
    """  # noqa: E501 - one line per paragraph, as the help prints it
    from curvetrack.experiments.sweep import load_sweep, run_sweep

    try:
        spec = load_sweep(sweep_file, overrides=set_, max_trials=trials)
    except ScenarioError as error:
        _fail(str(error))
    out_dir = out or Path("runs") / sweep_file.stem
    failures: list[str] = []
    with _Progress(f"sweep {sweep_file.stem}") as progress:
        summary = run_sweep(spec, out_dir, scheduler=scheduler, workers=workers, progress=progress, echo=typer.echo,
                            failures=failures)
    typer.echo(summary)
    if failures:
        raise typer.Exit(code=1)


@app.command()
def plot(
    run_dir: Path = typer.Argument(..., help="A run's output directory (with metrics.json, trajectory.npz)."),
) -> None:
    """Redraw the figures of a saved run and print its summary."""
    from curvetrack.experiments.result import RunResult

    if not (run_dir / "metrics.json").exists() or not (run_dir / "trajectory.npz").exists():
        _fail(f"{run_dir}: not a run directory (no metrics.json / trajectory.npz)")
    result = RunResult.load(run_dir)
    paths = result.plot(run_dir)
    typer.echo(result.summary())
    typer.echo("redrew " + ", ".join(str(p) for p in paths))


@app.command()
def bench(
    as_json: bool = typer.Option(False, "--json", help="Print the full report as JSON instead of tables."),
    quick: bool = typer.Option(False, "--quick", help="A seconds-long smoke run with the same shape (figures meaningless)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Also write the report to this JSON file."),
) -> None:
    """Speed, measured side by side in one run: every backend on the recorded local problems of
    short DMPC runs (median / p95 per solve, ratio, largest relative cost gap); the quadrotor
    cascade's real-time factor for 1, 8 and 64 vehicles; DMPC time per cycle for 12, 100 and
    1000 robots. Takes about 1.5 minutes (Ipopt solves 24 000 recorded problems). Run from the repository
    root (it reads scenarios/)."""
    from curvetrack.experiments.bench import bench_table, run_bench

    for needed in ("scenarios/dmpc-distributed-small.toml", "scenarios/quad-8.toml"):
        if not Path(needed).exists():
            _fail(f"{needed} not found: run curvetrack bench from the repository root")
    echo = (lambda _: None) if as_json else (lambda line: typer.echo(line, err=True))
    report = run_bench(quick=quick, echo=echo)
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(report, indent=2), encoding="utf-8")
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    info = report["machine"]
    typer.echo(f"machine: {info.get('cpu', info['machine'])}, {info['cpus']} CPUs, Python {info['python']}"
               f"; bench took {report['bench_wall_s']:.0f} s")
    typer.echo(bench_table(report))


@example_app.command("admm")
def example_admm(
    rho: float = typer.Option(1.0, "--rho", min=1e-9, help="ADMM penalty (the dissertation shows 1 and 5)."),
    iterations: int = typer.Option(20, "--iterations", min=1, max=100000, help="ADMM iterations."),
    as_json: bool = typer.Option(False, "--json", help="Print the final x_i, y_i and z as JSON."),
    out: Path = typer.Option(Path("runs/example-admm"), "--out", "-o", help="Where to draw the figure."),
) -> None:
    """The three-agent ADMM example of Sec. 2.6.1 (2.35)-(2.37), Figs. 2.7/2.8."""
    from curvetrack.admm.example import plot_admm_example, run_admm_example

    result = run_admm_example(rho=rho, iterations=iterations)
    out.mkdir(parents=True, exist_ok=True)
    figure = out / f"admm-rho{rho:g}.png"
    plot_admm_example(result, figure)
    if as_json:
        typer.echo(json.dumps(result.to_json(), indent=2))
    else:
        info = result.to_json()
        typer.echo(f"rho = {rho:g}, {iterations} iterations: z = ({info['z'][0]:.5f}, {info['z'][1]:.5f}), "
                   f"true optimum (3.4, 3.2), |z - x*| = {info['error_z']:.2e}")
        typer.echo(f"figure: {figure}")


def main() -> None:
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
