"""The ``curvetrack`` command line.

Invalid input exits with status 2 and one line on stderr naming the key and the rule; nothing
is written then.
"""

from __future__ import annotations

import contextlib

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


class _Interrupts:
    """Ctrl-C (SIGINT) during a run, by phase:

    - preparing (the estimate, the build, a DMPC's first cycle): nothing is on disk yet, so
      SIGINT keeps its default action and ends the process at once, also inside a long
      native call (a CasADi or Ipopt build) that Python could not interrupt;
    - running (from the first progress report): every Ctrl-C asks the loop to stop; it checks
      after each ADMM iteration (DMPC) or field period (quadrotors), within a second in
      practice, and what was finished is saved;
    - saving: remembered, never raised, so that every file is completed; then exit 130.

    A flag rather than an exception while running, because Ipopt swallows an exception raised
    inside a solve and CasADi turns one raised inside a conversion into a SystemError.
    """

    def __init__(self, announce: bool = True):
        self.requested = False
        self.running = False
        self.announce = announce
        self._previous = None
        self._installed = False

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, signal.SIG_DFL)
            self._installed = True
        return self

    def _handle(self, signum, frame):
        if not self.requested:
            typer.echo("curvetrack: stopping after the current step; the finished part is saved", err=True)
        self.requested = True

    def _arm(self, saving: bool = False) -> None:
        if not self.running:
            self.running = True
            if self.announce and not saving:
                typer.echo("curvetrack: running; Ctrl-C stops after the current step and saves what is finished",
                           err=True)
            if self._installed:
                import signal

                signal.signal(signal.SIGINT, self._handle)

    def progress(self, report):
        """Wrap a progress callback: the first report starts the running phase."""

        def call(done: int, total: int) -> None:
            self._arm()
            report(done, total)

        return call

    def saving(self) -> None:
        self._arm(saving=True)  # from here a Ctrl-C is only remembered

    def __call__(self) -> bool:
        return self.requested

    def __exit__(self, *exc):
        import signal

        if self._installed:
            signal.signal(signal.SIGINT, self._previous if self._previous is not None else signal.default_int_handler)
        return False


def _limits(max_memory: Optional[str], max_time: Optional[float]) -> tuple[Optional[float], Optional[float]]:
    from curvetrack.experiments.budget import parse_size

    memory = None
    if max_memory is not None:
        try:
            memory = parse_size(max_memory)
        except ValueError as error:
            _fail(f"--max-memory: {error}")
    if max_time is not None and not max_time > 0:
        _fail("--max-time: must be positive (seconds)")
    return memory, max_time


def _run_scenario(scenario, out, plots: bool, label: str, max_memory=None, max_time=None, quiet: bool = False,
                  simulate=None, also_save=None, report: bool = True):
    """Refuse what cannot run (before anything is written), run (``simulate``: in place of the
    kind's simulator), save (and ``also_save(directory)``, then ``report.html``); exit 130 if
    interrupted."""
    from curvetrack.experiments.runner import prepare_scenario, run_scenario
    from curvetrack.storage import prepare_output

    directory = prepare_output(out, create=False)  # checked now; save() creates it
    with _Interrupts(announce=not quiet) as interrupts:
        config = prepare_scenario(scenario, max_memory, max_time,
                                  warn=lambda text: typer.echo(f"curvetrack: warning: {text}", err=True))
        with _Progress(label) as progress:
            result = run_scenario(scenario, progress=interrupts.progress(progress), should_stop=interrupts,
                                  config=config, simulate=simulate)
        interrupts.saving()
        if result.metrics.get("interrupted") and not result.metrics.get("duration"):
            typer.echo("curvetrack: interrupted before the first step finished; nothing written", err=True)
            raise typer.Exit(code=130)
        result.save(directory, plots=plots)
        if also_save is not None:
            also_save(Path(directory))
        _write_report(Path(directory), report)
    if result.metrics.get("interrupted"):
        typer.echo(f"interrupted at t = {result.metrics['duration']:g} s; the finished cycles are saved in {out}/", err=True)
        raise typer.Exit(code=130)
    if interrupts.requested:  # Ctrl-C while saving, after the last cycle: the run is complete and saved
        raise typer.Exit(code=130)
    return result


def _write_report(directory: Path, wanted: bool) -> None:
    """report.html of a saved run (or, not wanted, none left from an earlier run). A report that
    fails costs a warning, never the saved results."""
    target = directory / "report.html"
    if not wanted:
        if target.exists():
            target.unlink()
        return
    from curvetrack.experiments.html import run_report

    try:
        run_report(directory, target)
    except Exception as error:  # noqa: BLE001 - the numbers are saved; the page is a view of them
        typer.echo(f"curvetrack: warning: report.html not written ({type(error).__name__}: {error})", err=True)


@contextlib.contextmanager
def _saved_run(directory: Path, cannot_write: str, *refusals: type):
    """Reading a saved run and writing from it (plot, report, animate): every failure is one
    line, exit 2 — a refusal as it says, a run whose files load but do not fit together as
    damaged, a file that cannot be written."""
    try:
        yield
    except (*_user_errors(), *refusals) as error:
        _fail(str(error))
    except (KeyError, IndexError, TypeError, ValueError) as error:  # consistent shapes, inconsistent content
        _fail(f"{directory}: damaged run ({type(error).__name__}: {error})")
    except OSError as error:
        _fail(f"{cannot_write} ({error.strerror or error})")


def _user_errors():
    from curvetrack.experiments.budget import BudgetError
    from curvetrack.experiments.result import RunDirectoryError
    from curvetrack.storage import OutputError

    return (ScenarioError, CompileError, BudgetError, RunDirectoryError, OutputError)


MAX_MEMORY_HELP = "Refuse a run estimated to need more memory, e.g. 8G [default: 3/4 of the memory available]."
MAX_TIME_HELP = "Refuse a run estimated (roughly) to take longer, in seconds [default: no limit]."


@app.command()
def run(
    scenario: Path = typer.Argument(..., help="Scenario file (TOML), e.g. scenarios/dmpc-distributed-small.toml or scenarios/quad-4.toml."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output directory.", show_default="runs/<scenario name>"),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Draw the figures."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output directory."),
    max_memory: Optional[str] = typer.Option(None, "--max-memory", help=MAX_MEMORY_HELP),
    max_time: Optional[float] = typer.Option(None, "--max-time", help=MAX_TIME_HELP),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html (a self-contained page: player, figures, metrics)."),
) -> None:
    """Run one scenario; write metrics.json, trajectory.npz, the plots and report.html into --out."""
    from curvetrack.scenario.load import load_scenario

    memory, seconds = _limits(max_memory, max_time)
    out_dir = Path("runs") / scenario.stem if out is None else out
    try:
        settings = load_scenario(scenario, set_)
        result = _run_scenario(settings, out_dir, plots, scenario.stem, memory, seconds, quiet, report=report)
    except _user_errors() as error:
        _fail(str(error))
    if quiet:
        typer.echo(str(out_dir))
    else:
        typer.echo(result.summary())
        typer.echo(f"wrote {out_dir}/ (metrics.json, trajectory.npz{', plots' if plots else ''}"
                   f"{', report.html' if report else ''})")


@app.command()
def demo(
    out: str = typer.Option(str(DEMO_OUT), "--out", "-o", help="Output directory."),
) -> None:
    """The 12-robot distributed DMPC on the small quartic curve (Sec. 5.2), 40 s."""
    from curvetrack.curves.library import NAMED_CURVES
    from curvetrack.scenario.settings import DmpcScenario

    # The same settings as scenarios/dmpc-distributed-small.toml (a test keeps them equal).
    settings = DmpcScenario.model_validate(
        {"kind": "dmpc", "name": "demo", "seed": 1, "duration": 40.0, "curve": {"expr": NAMED_CURVES["quartic-small"]}}
    )
    typer.echo("curvetrack demo: 12 robots, distributed MPC (ADMM, 5 iterations), small quartic curve, 40 s")
    try:
        result = _run_scenario(settings, out, True, "demo")
    except _user_errors() as error:
        _fail(str(error))
    typer.echo(result.summary())
    typer.echo(f"wrote {out}/: metrics.json, trajectory.npz, trajectories.png, W.png, solve_time.png, theta.png")
    if (Path(out) / "report.html").exists():
        typer.echo(f"open {Path(out).resolve() / 'report.html'} in a browser to watch the run")


@app.command()
def sweep(
    sweep_file: Path = typer.Argument(..., help="Sweep file (TOML), e.g. sweeps/fig5-12.toml or sweeps/quad-figure-eight-starts.toml."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output directory.", show_default="runs/<sweep name>"),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a running dask scheduler, e.g. tcp://127.0.0.1:8786 (checked before the sweep starts)."),
    workers: int = typer.Option(2, "--workers", min=1, max=1024, help="Worker processes of the local cluster."),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE in every trial's scenario (not a key of the grid); repeatable."),
    trials: Optional[int] = typer.Option(None, "--trials", min=1, help="Cap the trials per configuration."),
    max_memory: Optional[str] = typer.Option(None, "--max-memory", help="Refuse a trial estimated to need more memory, e.g. 8G [default: 3/4 of the memory available, shared by the workers]."),
    max_time: Optional[float] = typer.Option(None, "--max-time", help="Refuse a trial estimated (roughly) to take longer, in seconds [default: no limit]."),
) -> None:
    """Monte Carlo study of any scenario kind (DMPC, cascade, tracking) on dask.distributed; resumable: finished trials are kept and skipped.

    A trial is identified by all its settings: a changed --set or sweep file runs new trials beside the old ones (which are kept, not reported). Writes results.csv (a row per trial), collisions.csv (a row per configuration: collisions, and lost vehicles for quadrotors) and box plots. Ctrl-C stops the sweep, keeps every finished trial and exits with 130. Exit status 1 if a trial failed (it is not stored, so the next run retries it).
    """  # noqa: E501 - one line per paragraph, as the help prints it
    from curvetrack.experiments.budget import default_max_memory
    from curvetrack.experiments.sweep import check_scheduler, load_sweep, run_sweep
    from curvetrack.storage import prepare_output

    memory, seconds = _limits(max_memory, max_time)
    if memory is None and scheduler is None:
        memory = default_max_memory() / workers
    out_dir = Path("runs") / sweep_file.stem if out is None else out
    try:
        spec = load_sweep(sweep_file, overrides=set_, max_trials=trials, max_memory=memory, max_time=seconds)
        if scheduler is not None:
            check_scheduler(scheduler)
        out_dir = prepare_output(out_dir)
    except _user_errors() as error:
        _fail(str(error))
    failures: list[str] = []
    try:
        with _Progress(f"sweep {sweep_file.stem}") as progress:
            summary = run_sweep(spec, out_dir, scheduler=scheduler, workers=workers, progress=progress, echo=typer.echo,
                                failures=failures)
    except KeyboardInterrupt:
        typer.echo(f"curvetrack: sweep interrupted; every finished trial is kept in {out_dir}/ (run it again to resume)",
                   err=True)
        raise typer.Exit(code=130) from None
    typer.echo(summary)
    if failures:
        raise typer.Exit(code=1)


def _swarm_settings(scenario: Path, set_: List[str]):
    """A validated distributed ``kind = "dmpc"`` scenario for the swarm's processes."""
    from curvetrack.scenario.load import load_scenario

    settings = load_scenario(scenario, set_)
    if getattr(settings, "kind", None) != "dmpc":
        raise ScenarioError('kind: the swarm runs the distributed MPC (kind = "dmpc")')
    if settings.mpc.mode != "distributed":
        raise ScenarioError('mpc.mode: the swarm runs the distributed MPC (mode = "distributed")')
    return settings


PACE_HELP = "1: real time (a cycle lasts mpc.dt); 0: as fast as the agents answer (the world waits for every live agent)."


@app.command()
def swarm(
    scenario: Path = typer.Argument(..., help="A distributed DMPC scenario (TOML), e.g. scenarios/dmpc-distributed-small.toml."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output directory.", show_default="runs/<scenario name>-swarm"),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable."),
    pace: float = typer.Option(0.0, "--pace", min=0.0, max=1000.0, help=PACE_HELP),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Draw the figures."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output directory."),
    wait: float = typer.Option(120.0, "--wait", min=0.1, help="Seconds the world waits for every agent to appear."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html (a self-contained page: player, figures, metrics)."),
) -> None:
    """One process per robot over Zenoh: a world and an agent per robot on this host (loopback only).

    The world integrates the plants, sends each robot its measured state every cycle, applies the thetas the agents send back and records the run (the files of 'run', plus network.json); each agent is its robot's part of Algorithm 4.1, talking to its neighbours directly. Ctrl-C stops every process within about 2 s and saves the finished cycles."""
    from curvetrack.experiments.runner import prepare_scenario
    from curvetrack.storage import prepare_output
    from curvetrack.swarm.launch import run_swarm

    out_dir = str(Path("runs") / f"{scenario.stem}-swarm") if out is None else out
    try:
        settings = _swarm_settings(scenario, set_)
        prepare_output(out_dir, create=False)
        prepare_scenario(settings, warn=lambda text: typer.echo(f"curvetrack: warning: {text}", err=True))
    except _user_errors() as error:
        _fail(str(error))
    code = run_swarm(scenario, set_, out_dir, settings.robots.count, pace, plots, quiet, wait,
                     echo=lambda text: typer.echo(text, err=True), report=report)
    if code:
        raise typer.Exit(code=code)


@app.command()
def world(
    scenario: Path = typer.Argument(..., help="A distributed DMPC scenario (TOML)."),
    listen: str = typer.Option(..., "--listen", help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447."),
    run: Optional[str] = typer.Option(None, "--run", help="Run name in the key expressions (agents give the same).", show_default="the scenario file's name"),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="Output directory.", show_default="runs/<scenario name>-swarm"),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable."),
    pace: float = typer.Option(0.0, "--pace", min=0.0, max=1000.0, help=PACE_HELP),
    wait: float = typer.Option(60.0, "--wait", min=0.1, help="Seconds to wait for every agent to appear."),
    plots: bool = typer.Option(True, "--plots/--no-plots", help="Draw the figures."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print only the output directory."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write report.html (a self-contained page: player, figures, metrics)."),
) -> None:
    """The world of a swarm run alone: the robots' bodies, their measured states out, their thetas in, the record."""
    from curvetrack.storage import write_json_atomic
    from curvetrack.swarm.bus import EndpointError, check_endpoint
    from curvetrack.swarm.launch import run_name
    from curvetrack.swarm.world import WorldError, run_world

    out_dir = str(Path("runs") / f"{scenario.stem}-swarm") if out is None else out
    network: dict = {}
    echo = (lambda _: None) if quiet else (lambda text: typer.echo(text, err=True))

    def simulate(settings, config, progress, should_stop):
        trace, report = run_world(settings, config, listen, run or run_name(scenario.stem, unique=False), pace, wait,
                                  progress=progress, should_stop=should_stop, echo=echo)
        network.update(report)
        return trace

    try:
        check_endpoint(listen, "--listen")
        result = _run_scenario(_swarm_settings(scenario, set_), out_dir, plots, f"{scenario.stem} (world)", quiet=quiet,
                               simulate=simulate,
                               also_save=lambda directory: write_json_atomic(directory / "network.json", network),
                               report=report)
    except (EndpointError, WorldError) as error:
        _fail(str(error))
    except _user_errors() as error:
        _fail(str(error))
    if quiet:
        typer.echo(out_dir)
        return
    typer.echo(result.summary())
    latency = network["cycle_latency_ms"]
    if latency["median"] is not None:
        typer.echo(f"cycle latency (states out -> every theta in) median {latency['median']:.1f} ms, p95 "
                   f"{latency['p95']:.1f} ms, max {latency['max']:.1f} ms; missed thetas {network['missed_thetas']}; "
                   f"{network['messages_per_cycle']:.0f} messages and {network['bytes_per_cycle']:.0f} bytes per cycle")
    typer.echo(f"wrote {out_dir}/ (metrics.json, trajectory.npz, network.json{', plots' if plots else ''})")


@app.command()
def agent(
    scenario: Path = typer.Argument(..., help="The world's scenario (TOML), with the same --set overrides."),
    robot: int = typer.Option(..., "--robot", help="The robot this agent is (0-based)."),
    connect: str = typer.Option(..., "--connect", help="The world's Zenoh endpoint, e.g. tcp/127.0.0.1:7447."),
    run: Optional[str] = typer.Option(None, "--run", help="Run name (the world's).", show_default="the scenario file's name"),
    set_: List[str] = typer.Option([], "--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable."),
    pace: float = typer.Option(0.0, "--pace", min=0.0, max=1000.0, help=PACE_HELP),
    wait: float = typer.Option(30.0, "--wait", min=0.1, help="Seconds to wait for the world to appear."),
    listen: Optional[str] = typer.Option(None, "--listen", help="Endpoint for other agents to reach this one.", show_default="tcp/<the world's host>:0"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
) -> None:
    """One robot's agent of a swarm run: its part of Algorithm 4.1, over Zenoh, until the world stops."""
    from curvetrack.swarm.agent import AgentError, run_agent
    from curvetrack.swarm.bus import EndpointError, check_endpoint
    from curvetrack.swarm.launch import run_name

    try:
        check_endpoint(connect, "--connect")
        settings = _swarm_settings(scenario, set_)
        report = run_agent(settings, robot, connect, run or run_name(scenario.stem, unique=False), pace, wait,
                           listen=listen, echo=(lambda _: None) if quiet else (lambda t: typer.echo(t, err=True)))
    except (EndpointError, AgentError) as error:
        _fail(str(error))
    except _user_errors() as error:
        _fail(str(error))
    if not quiet:
        typer.echo(f"agent {robot}: {report['cycles']} cycles, {report['sent']} messages sent, {report['lost']} lost")


@app.command("report")
def report_command(
    directory: Path = typer.Argument(..., help="A run's output directory (metrics.json, trajectory.npz) or a sweep's (collisions.csv, results.csv)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="The HTML file to write.", show_default="DIRECTORY/report.html"),
) -> None:
    """One self-contained HTML page of a run (a player to watch it, its figures, metrics and scenario) or of a sweep (box plots, configurations, trials); it opens offline."""
    from curvetrack.experiments.html import ReportError, report

    if out == "":
        _fail("--out: give a file name")
    with _saved_run(directory, "cannot write the report", ReportError):
        path = report(directory, None if out is None else Path(out))
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


@app.command("animate")
def animate_command(
    run_dir: Path = typer.Argument(..., help="A run's output directory (metrics.json, trajectory.npz, scenario.json)."),
    out: Optional[str] = typer.Option(None, "--out", "-o", help="The file to write: .mp4 or .gif.", show_default="RUN_DIR/animation.mp4"),
    fps: float = typer.Option(20.0, "--fps", help="Frames per second of the video."),
    speed: float = typer.Option(1.0, "--speed", help="Simulated seconds per second of video."),
    colour: str = typer.Option("distance", "--colour", help="Colour robots by 'distance' (to the curve) or 'theta' (theta_2)."),
    links: bool = typer.Option(True, "--links/--no-links", help="Draw neighbour links within range."),
) -> None:
    """An MP4 (or GIF) of a saved run: the curve, the robots with trails, links, the time and W(t), collisions marked; a 3-D view for quadrotors."""
    from curvetrack.experiments.animate import AnimationError, animate

    if out == "":
        _fail("--out: give a file name")
    if colour not in ("distance", "theta"):
        _fail(f"--colour: {colour!r} is not 'distance' or 'theta'")
    with _saved_run(run_dir, "cannot write the animation", AnimationError), _Progress("animate") as progress:
        path = animate(run_dir, None if out is None else Path(out), fps=fps, speed=speed, colour=colour, links=links,
                       progress=progress)
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


@app.command()
def plot(
    run_dir: Path = typer.Argument(..., help="A run's output directory (with metrics.json, trajectory.npz, scenario.json)."),
) -> None:
    """Redraw the figures of a saved run and print its summary."""
    from curvetrack.experiments.result import RunResult

    with _saved_run(run_dir, f"{run_dir}: cannot write the figures"):
        result = RunResult.load(run_dir)
        paths = result.plot(run_dir)
    typer.echo(result.summary())
    typer.echo("redrew " + ", ".join(str(p) for p in paths))


@app.command()
def bench(
    as_json: bool = typer.Option(False, "--json", help="Print the full report as JSON instead of tables."),
    quick: bool = typer.Option(False, "--quick", help="A seconds-long smoke run with the same shape (figures meaningless)."),
    contention: bool = typer.Option(False, "--contention", help="Instead: the 12-robot fast DMPC, a 1000-robot cycle and quad-8 with 0, 1 and 3 competing busy processes (started and stopped here), default threads vs one thread, and their ratio (about 2 minutes)."),
    out: Optional[Path] = typer.Option(None, "--out", "-o", help="Also write the report to this JSON file."),
) -> None:
    """Speed, measured side by side in one run: every backend on the recorded local problems of
    short DMPC runs (median / p95 per solve, ratio, largest relative cost gap); the quadrotor
    cascade's real-time factor for 1, 8 and 64 vehicles; DMPC time per cycle for 12, 100 and
    1000 robots. Takes about 1.5 minutes (Ipopt solves 24 000 recorded problems). Run from the repository
    root (it reads scenarios/)."""
    from curvetrack.experiments.bench import bench_table, machine, run_bench
    from curvetrack.experiments.contention import contention_table, run_contention

    for needed in ("scenarios/dmpc-distributed-small.toml", "scenarios/quad-8.toml"):
        if not Path(needed).exists():
            _fail(f"{needed} not found: run curvetrack bench from the repository root")
    if out is not None:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            _fail(f"--out {out}: cannot create its directory ({error.strerror or error})")
        if out.is_dir():
            _fail(f"--out {out}: is a directory (give a file name)")
    echo = (lambda _: None) if as_json else (lambda line: typer.echo(line, err=True))
    if contention:
        report = {"machine": machine(), "quick": quick, "contention": run_contention(quick=quick, echo=echo)}
    else:
        report = run_bench(quick=quick, echo=echo)
    if out is not None:
        from curvetrack.storage import write_json_atomic

        write_json_atomic(out, report)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    info = report["machine"]
    if contention:
        typer.echo(f"machine: {info.get('cpu', info['machine'])}, {info['cpus']} CPUs, Python {info['python']}; "
                   f"default: up to {report['contention']['default_threads_idle']} threads, as many as other processes "
                   "leave cores free")
        typer.echo(contention_table(report["contention"]))
        return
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
    from curvetrack.storage import OutputError, prepare_output

    try:
        prepare_output(out)
    except OutputError as error:
        _fail(str(error))
    result = run_admm_example(rho=rho, iterations=iterations)
    figure = out / f"admm-rho{rho:g}.png"
    plot_admm_example(result, figure)
    if as_json:
        typer.echo(json.dumps(result.to_json(), indent=2))
    else:
        info = result.to_json()
        typer.echo(f"rho = {rho:g}, {iterations} iterations: z = ({info['z'][0]:.5f}, {info['z'][1]:.5f}), "
                   f"true optimum (3.4, 3.2), |z - x*| = {info['error_z']:.2e}")
        typer.echo(f"figure: {figure}")


def one_line_usage_error(error: BaseException) -> Optional[str]:
    """A malformed command line (click's usage errors) as one line, None for anything else; the
    bare ``curvetrack`` prints the help instead."""
    from typer._click import exceptions as click_errors

    if isinstance(error, click_errors.NoArgsIsHelpError):
        typer.echo(error.ctx.get_help() if error.ctx is not None else "curvetrack --help")
        sys.exit(0)
    if isinstance(error, click_errors.ClickException):
        message = " ".join(error.format_message().split())
        command = getattr(getattr(error, "ctx", None), "command_path", None)
        return f"{message} (see '{command} --help')" if command else message
    return None


def main(argv: Optional[List[str]] = None) -> None:
    """The console entry point: every refusal is one line on stderr and exit status 2, also a
    malformed command line (click's usage errors); an unexpected error is one line and exit 1
    (``CURVETRACK_DEBUG=1`` shows its traceback)."""
    import os

    try:
        code = app(args=argv, standalone_mode=False)
    except KeyboardInterrupt:
        typer.echo("curvetrack: interrupted", err=True)
        sys.exit(130)
    except Exception as error:  # noqa: BLE001 - the last resort: never a traceback for a user
        message = one_line_usage_error(error)
        if message is not None:
            typer.echo(f"curvetrack: error: {message}", err=True)
            sys.exit(2)
        if os.environ.get("CURVETRACK_DEBUG"):
            raise
        if isinstance(error, _user_errors()):
            typer.echo(f"curvetrack: error: {error}", err=True)
            sys.exit(2)
        first = (str(error).strip().splitlines() or [""])[0]
        typer.echo(f"curvetrack: internal error: {type(error).__name__}: {first} "
                   "(please report it; CURVETRACK_DEBUG=1 shows the traceback)", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
