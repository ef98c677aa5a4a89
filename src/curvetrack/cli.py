"""The ``curvetrack`` command line: it parses options and prints; the work is the library's.

Invalid input exits with status 2 and one line on stderr naming the key and the rule; nothing
is written then. A scenario or sweep is a file, or the name of one shipped with curvetrack
(``curvetrack run dmpc-distributed-small``).
"""

from __future__ import annotations

import contextlib
import enum
import json
import sys
from pathlib import Path
from typing import Annotated, List, Optional

import typer

from curvetrack.codegen import CompileError
from curvetrack.console import Interrupts, Progress, echo
from curvetrack.params import ScenarioError
from curvetrack.scenario.load import load_scenario

app = typer.Typer(
    help="Multi-robot curve tracking with collision avoidance: run the dissertation's experiments and your own.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)
example_app = typer.Typer(help="The dissertation's worked examples.", no_args_is_help=True)
app.add_typer(example_app, name="example")

# -- the options, each defined once ---------------------------------------------------------------
SCENARIO_HELP = ("A scenario file (TOML) or the name of a shipped one, e.g. dmpc-distributed-small, quad-4 "
                 "(curvetrack list shows them).")
Sets = Annotated[List[str], typer.Option("--set", help="Override KEY=VALUE (dotted key, TOML value); repeatable.")]
Out = Annotated[Optional[str], typer.Option("--out", "-o", help="Output directory.", show_default="runs/<scenario name>")]
OutSweep = Annotated[Optional[str], typer.Option("--out", "-o", help="Output directory.", show_default="runs/<sweep name>")]
OutSwarm = Annotated[Optional[str], typer.Option("--out", "-o", help="Output directory.",
                                                 show_default="runs/<scenario name>-swarm")]
Wait = "Seconds to wait for every agent (one per robot: robots.count of them) to appear and be ready."
Plots = Annotated[bool, typer.Option("--plots/--no-plots", help="Draw the figures.")]
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="Print only the output directory.")]
Report = Annotated[bool, typer.Option("--report/--no-report",
                                      help="Write report.html (a self-contained page: player, figures, metrics).")]
MaxMemory = Annotated[Optional[str], typer.Option(
    "--max-memory", help="Refuse a run estimated to need more memory, e.g. 8G.",
    show_default="3/4 of the memory available")]
Force = Annotated[bool, typer.Option("--force", help=(
    "Write into --out even if it holds files that are not a run's (they are kept; the run's own files are "
    "replaced one by one). Without it a run replaces a previous run there whole, once the new one is complete."))]
MaxTime = Annotated[Optional[float], typer.Option(
    "--max-time", help="Refuse a run estimated (roughly) to take longer, in seconds.", show_default="no limit")]
class FilterSite(str, enum.Enum):
    agents = "agents"
    world = "world"


FilterIn = Annotated[FilterSite, typer.Option("--filter-in", help=(
    "Where the safety filter runs (with safety.filter on): 'agents', each robot's agent filters its own command "
    "at every sub-step on what its range sensors see; 'world', the world filters every robot, as 'run' does."))]
Pace = Annotated[float, typer.Option("--pace", min=0.0, max=1000.0, help=(
    "1: real time (a cycle lasts mpc.dt); 0: as fast as the agents answer (the world waits for every live agent)."))]
RunName = Annotated[Optional[str], typer.Option("--run", help="Run name in the key expressions (world and agents give "
                                                "the same).", show_default="the scenario's file name")]


def _fail(message: str) -> None:
    """One line (echo escapes the control characters and line breaks of a user's text), exit 2."""
    echo(f"curvetrack: error: {message}", err=True)
    raise typer.Exit(code=2)


def _unwritten(message: str) -> None:
    """A save that could not complete (the input was fine): one line, exit 1."""
    echo(f"curvetrack: error: {message}", err=True)
    raise typer.Exit(code=1)


def _warn(text: str) -> None:
    echo(f"curvetrack: warning: {text}", err=True)


def _user_errors():
    from curvetrack.experiments.budget import BudgetError
    from curvetrack.experiments.result import RunDirectoryError
    from curvetrack.storage import OutputError
    from curvetrack.studies.sweep import SweepDirectoryError
    from curvetrack.swarm import SwarmError
    from curvetrack.views.animate import AnimationError
    from curvetrack.views.html import ReportTooLarge

    return (ScenarioError, CompileError, BudgetError, RunDirectoryError, SweepDirectoryError, OutputError, SwarmError,
            AnimationError, ReportTooLarge)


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


def _execute(scenario: str, sets: List[str], out: str, label: str, plots: bool = True, report: bool = True,
             quiet: bool = False, memory=None, seconds=None, world=None, force: bool = False):
    """A whole run (:func:`curvetrack.experiments.runner.execute`) of the scenario (a file or a
    shipped name) with its overrides, a progress bar and Ctrl-C handling; exit 130 if interrupted
    (what was finished is saved). ``world(settings)``: a swarm's world that simulates the run."""
    from curvetrack.experiments.runner import NothingFinished, execute
    from curvetrack.storage import SaveError

    settings = load_scenario(scenario, sets)
    place = world(settings) if world is not None else None
    simulation = {} if place is None else {"simulate": place.simulate, "extra": place.files}
    with Interrupts(announce=not quiet) as interrupts, Progress(label) as progress:
        try:
            result = execute(settings, out, plots=plots, report=report, max_memory=memory, max_time=seconds,
                             warn=_warn, progress=interrupts.progress(progress), should_stop=interrupts,
                             saving=interrupts.saving, force=force, **simulation)
        except SaveError as error:
            result = _unsaved(error, plots, report, simulation)
        except NothingFinished:
            echo("curvetrack: interrupted before the first step finished; nothing written", err=True)
            raise typer.Exit(code=130) from None
    if result.metrics.interrupted:
        echo(f"interrupted at t = {result.metrics.duration:g} s; the finished cycles are saved in {out}/", err=True)
        raise typer.Exit(code=130)
    if interrupts.requested:  # Ctrl-C while saving, after the last cycle: the run is complete and saved
        raise typer.Exit(code=130)
    return result, place


def _unsaved(error, plots: bool, report: bool, simulation: dict):
    """A save that could not complete: one line, exit 1. When the data fits nowhere and a person
    is at the terminal, the run is kept in memory while they free space or name another place."""
    from curvetrack.storage import OutputError, SaveError

    while error.kept is None and error.payload is not None and sys.stdin.isatty() and sys.stderr.isatty():
        echo(f"curvetrack: {error}", err=True)
        try:
            answer = input("free some space and press Enter to try again, or type another directory "
                           "(Ctrl-C gives the run up): ").strip()
        except (EOFError, KeyboardInterrupt):
            break
        target = Path(answer) if answer else error.target
        extra = simulation.get("extra")
        try:
            error.payload.save(target, plots=plots, report=report, extra=extra() if extra is not None else {},
                               warn=_warn)
            echo(f"saved in {target}/", err=True)
            return error.payload
        except SaveError as again:
            error = again
        except OutputError as refused:
            echo(f"curvetrack: error: {refused}", err=True)
    _unwritten(str(error))


def _written(out, plots: bool, report: bool, extra: str = "") -> str:
    return (f"wrote {out}/ (metrics.json, trajectory.npz{extra}{', plots' if plots else ''}"
            f"{', report.html' if report else ''})")


@app.command()
def run(
    scenario: Annotated[str, typer.Argument(help=SCENARIO_HELP)],
    out: Out = None, set_: Sets = [], plots: Plots = True, quiet: Quiet = False, max_memory: MaxMemory = None,
    max_time: MaxTime = None, report: Report = True, force: Force = False,
) -> None:
    """Run one scenario; write metrics.json, trajectory.npz, the plots and report.html into --out.

    The files are written beside --out and moved into it at once when all are complete, replacing a previous run there; a save that cannot complete (a full disk) leaves --out as it was, says where the data went instead, and exits with 1."""  # noqa: E501
    memory, seconds = _limits(max_memory, max_time)
    stem = Path(scenario).stem
    out_dir = str(Path("runs") / stem) if out is None else out
    try:
        result, _ = _execute(scenario, set_, out_dir, stem, plots, report, quiet, memory, seconds, force=force)
    except _user_errors() as error:
        _fail(str(error))
    if quiet:
        echo(str(out_dir))
        return
    echo(result.summary())
    echo(_written(out_dir, plots, report))


@app.command()
def demo(out: Annotated[str, typer.Option("--out", "-o", help="Output directory.")] = "runs/demo") -> None:
    """The 12-robot distributed DMPC on the small quartic curve (Sec. 5.2), 40 s: the shipped
    dmpc-distributed-small scenario."""
    echo("curvetrack demo: 12 robots, distributed MPC (ADMM, 5 iterations), small quartic curve, 40 s")
    try:
        result, _ = _execute("dmpc-distributed-small", ['name="demo"'], out, "demo")
    except _user_errors() as error:
        _fail(str(error))
    echo(result.summary())
    echo(f"wrote {out}/: metrics.json, trajectory.npz, trajectories.png, W.png, solve_time.png, theta.png, "
               "report.html")
    echo(f"open {Path(out).resolve() / 'report.html'} in a browser to watch the run")


@app.command("list")
def list_command() -> None:
    """The scenarios and sweeps shipped with curvetrack (run them by name, or copy one to start your own)."""
    from curvetrack.scenario.library import data_directory, shipped

    for what in ("scenario", "sweep"):
        echo(f"{what}s ({data_directory(what)}):")
        for name in shipped(what):
            echo(f"  {name}")


@app.command()
def sweep(
    sweep_file: Annotated[str, typer.Argument(help="A sweep file (TOML) or the name of a shipped one, e.g. fig5-12, "
                                              "quad-figure-eight-starts.")],
    out: OutSweep = None,
    scheduler: Annotated[Optional[str], typer.Option(
        "--scheduler", help="Address of a running dask scheduler, e.g. tcp://127.0.0.1:8786 (checked before the sweep "
        "starts).")] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, max=1024,
                                         help="Worker processes of the local cluster.")] = 2,
    set_: Annotated[List[str], typer.Option("--set", help="Override KEY=VALUE in every trial's scenario (not a key of "
                                            "the grid); repeatable.")] = [],
    trials: Annotated[Optional[int], typer.Option("--trials", min=1, help="Cap the trials per configuration.")] = None,
    max_memory: Annotated[Optional[str], typer.Option(
        "--max-memory", help="Refuse a trial estimated to need more memory, e.g. 8G.",
        show_default="3/4 of the memory available, shared by the workers")] = None,
    max_time: Annotated[Optional[float], typer.Option(
        "--max-time", help="Refuse a trial estimated (roughly) to take longer, in seconds.",
        show_default="no limit")] = None,
) -> None:
    """Monte Carlo study of any scenario kind (DMPC, cascade, tracking) on dask.distributed; resumable: finished trials are kept and skipped.

    A trial is identified by all its settings: a changed --set or sweep file runs new trials beside the old ones (which are kept, not reported). Writes results.csv (a row per trial), collisions.csv (a row per configuration: collisions, and lost vehicles for quadrotors) and box plots. Ctrl-C stops the sweep, keeps every finished trial and exits with 130. Exit status 1 if a trial failed (it is not stored, so the next run retries it). The shipped studies take minutes: fig5-12 about 4 min, fig5-14 about 3.5 min, baselines about 20 min on two cores.
    """  # noqa: E501 - one line per paragraph, as the help prints it
    from curvetrack.experiments.budget import default_max_memory
    from curvetrack.scenario.library import resolve
    from curvetrack.storage import SaveError, prepare_output
    from curvetrack.studies.sweep import check_scheduler, load_sweep, run_sweep

    memory, seconds = _limits(max_memory, max_time)
    if memory is None and scheduler is None:
        memory = default_max_memory() / workers
    failures: list[str] = []
    try:
        path = resolve(sweep_file, "sweep")
        spec = load_sweep(path, overrides=set_, max_trials=trials, max_memory=memory, max_time=seconds)
        if scheduler is not None:
            check_scheduler(scheduler)
        out_dir = prepare_output(Path("runs") / path.stem if out is None else out, create=False)
        with Progress(f"sweep {path.stem}") as progress:
            summary = run_sweep(spec, out_dir, scheduler=scheduler, workers=workers, progress=progress, echo=echo,
                                failures=failures)
    except _user_errors() as error:
        _fail(str(error))
    except SaveError as error:
        _unwritten(str(error))
    except KeyboardInterrupt:
        echo(f"curvetrack: sweep interrupted; every finished trial is kept in {out_dir}/ (run it again to resume)",
                   err=True)
        raise typer.Exit(code=130) from None
    echo(summary, lines=True)
    if failures:
        raise typer.Exit(code=1)


@app.command()
def tune(
    scenario: Annotated[str, typer.Argument(help="A DMPC scenario (TOML, or a shipped name), e.g. dmpc-baseline.")],
    trials: Annotated[int, typer.Option("--trials", help="Optuna trials to finish (a resumed study counts the "
                                        "finished ones).")] = 40,
    seeds: Annotated[int, typer.Option("--seeds", help="Runs per trial: the scenario's seed + 0, 1, ...")] = 6,
    held_out: Annotated[int, typer.Option("--held-out", help="Seeds for the final evaluation of the chosen settings "
                                          "(seed + 1000, ...); 0: none.")] = 10,
    objective: Annotated[List[str], typer.Option(
        "--objective", help="An objective (repeatable): time_to_W_below_1, W_final, on_curve, compute_ms.",
        show_default="time_to_W_below_1, W_final, on_curve")] = [],
    param: Annotated[List[str], typer.Option(
        "--param", help="A setting to search (repeatable): KEY=LOW:HIGH, KEY=LOW:HIGH:log (whole numbers when both "
        "are) or KEY=A|B|C.", show_default="the weights, the repulsion's reach, horizon, ADMM iterations, rho, reset")] = [],
    across: Annotated[List[str], typer.Option(
        "--across", help="Score every setting on each value of a key (repeatable: every combination), e.g. "
        "'curve.name=quartic-small|quartic-big|star'.")] = [],
    out: Annotated[Optional[str], typer.Option("--out", "-o", help="Output directory.",
                                               show_default="runs/tune-<scenario name>")] = None,
    study: Annotated[Optional[str], typer.Option("--study", help="The study's SQLite file.",
                                                 show_default="<out>/study.db")] = None,
    set_: Sets = [],
    workers: Annotated[int, typer.Option("--workers", min=1, max=1024, help="Worker processes of the local cluster.")] = 2,
    sampler_seed: Annotated[int, typer.Option("--sampler-seed", help="Seed of Optuna's sampler (TPE).")] = 0,
) -> None:
    """Tune the MPC's weights and settings with Optuna: several objectives at once, collisions as a constraint.

    Every trial runs the scenario on the same seeds (through the sweep machinery, on dask); the study is an SQLite file that resumes: run the same command again after Ctrl-C and no finished trial is repeated. When every trial is done, the chosen settings (the feasible Pareto trial with the most runs on the curve, then the earliest W < 1) are run on held-out seeds beside the scenario's own, and written: tune.json, chosen.toml (a scenario file), pareto.png and report.html. 40 trials of 6 seeds of dmpc-distributed-small took 11 minutes on two busy cores.
    """  # noqa: E501 - one line per paragraph, as the help prints it
    from curvetrack.storage import prepare_output
    from curvetrack.studies.tune import load_tune, run_tune

    out_dir = None
    try:
        spec = load_tune(scenario, set_, objective, param, trials, seeds, held_out, across, sampler_seed)
        out_dir = prepare_output(Path("runs") / f"tune-{Path(spec.source).stem}" if out is None else out, create=False)
        study_path = Path(study) if study is not None else out_dir / "study.db"
        with Progress(f"tune {spec.name}") as progress:
            outcome = run_tune(spec, out_dir, study_path, workers=workers, echo=echo, progress=progress)
    except _user_errors() as error:
        _fail(str(error))
    except KeyboardInterrupt:
        echo(f"curvetrack: tune interrupted; every finished trial is kept in {out_dir}/ (run the same command "
                   "again to resume)", err=True)
        raise typer.Exit(code=130) from None
    if outcome.chosen is None:
        echo("no feasible trial: every setting tried collided; nothing chosen")
        raise typer.Exit(code=1)
    echo(f"chosen: trial {outcome.chosen}: " + ", ".join(f"{k} = {v}" for k, v in outcome.params.items()))
    for label, score in (("tuning seeds", outcome.tuning), ("held-out seeds", outcome.held_out),
                         ("base, held-out seeds", outcome.base_held_out)):
        if score is not None:
            echo(f"  {label}: " + ", ".join(f"{k} {v:.4g}" for k, v in score.values.items())
                       + f", collisions {score.collisions} in {score.runs} runs")
    echo(f"wrote {out_dir}/ (study.db, tune.json, chosen.toml, pareto.png, report.html)")
    if outcome.held_out is not None and outcome.held_out.collisions:
        _warn(f"the chosen settings collided on the held-out seeds (collisions {outcome.held_out.collisions} in "
              f"{outcome.held_out.runs} runs): score on more --seeds, or add safety.filter = \"cbf\"")
    if outcome.failed:
        raise typer.Exit(code=1)


@app.command()
def swarm(
    scenario: Annotated[str, typer.Argument(help="A distributed DMPC scenario (TOML, or a shipped name), e.g. "
                                            "dmpc-distributed-small.")],
    out: OutSwarm = None,
    set_: Sets = [], pace: Pace = 0.0, plots: Plots = True, quiet: Quiet = False,
    wait: Annotated[float, typer.Option("--wait", min=0.1, help=Wait)] = 120.0,
    report: Report = True, max_memory: MaxMemory = None,
    max_agents: Annotated[Optional[int], typer.Option("--max-agents", min=1, help=(
        "Refuse a swarm of more agent processes than this."), show_default="32 per core")] = None,
    filter_in: FilterIn = FilterSite.agents, force: Force = False,
) -> None:
    """One process per robot over Zenoh: this process is the world, and an agent process per robot is started on this host (loopback only).

    The world integrates the plants, sends each robot its measured state every cycle, applies the thetas the agents send back and records the run (the files of 'run', plus network.json); each agent is its robot's part of Algorithm 4.1, talking to its neighbours directly. Ctrl-C stops every process within about 2 s and saves the finished cycles."""
    from curvetrack.swarm.launch import Swarm

    memory, _ = _limits(max_memory, None)
    stem = Path(scenario).stem
    out_dir = str(Path("runs") / f"{stem}-swarm") if out is None else out
    say = (lambda _: None) if quiet else _say
    try:
        result, place = _execute(scenario, set_, out_dir, f"{stem} (swarm)", plots, report, quiet, memory,
                                 world=lambda settings: Swarm(settings, stem, pace, wait, echo=say, max_memory=memory,
                                                              max_agents=max_agents, filter_in=filter_in.value),
                                 force=force)
    except _user_errors() as error:
        _fail(str(error))
    _world_summary(result, place.network, out_dir, plots, report, quiet)


def _say(text: str) -> None:
    echo(text, err=True)


def _world_summary(result, network: dict, out_dir: str, plots: bool, report: bool, quiet: bool) -> None:
    if quiet:
        echo(out_dir)
        return
    echo(result.summary())
    latency = network["cycle_latency_ms"]
    if latency["median"] is not None:
        echo(f"cycle latency (states out -> every theta in) median {latency['median']:.1f} ms, p95 "
                   f"{latency['p95']:.1f} ms, max {latency['max']:.1f} ms; missed thetas {network['missed_thetas']}; "
                   f"{network['messages_per_cycle']:.0f} messages and {network['bytes_per_cycle']:.0f} bytes per cycle")
    echo(_written(out_dir, plots, report, extra=", network.json"))


@app.command()
def world(
    scenario: Annotated[str, typer.Argument(help="A distributed DMPC scenario (TOML, or a shipped name).")],
    listen: Annotated[str, typer.Option("--listen", help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447.")],
    run: RunName = None,
    out: OutSwarm = None,
    set_: Sets = [], pace: Pace = 0.0,
    wait: Annotated[float, typer.Option("--wait", min=0.1, help=Wait)] = 60.0,
    plots: Plots = True, quiet: Quiet = False, report: Report = True, filter_in: FilterIn = FilterSite.agents,
    force: Force = False,
) -> None:
    """The world of a swarm run alone: the robots' bodies, their measured states out, their thetas in, the record.

    It needs one 'curvetrack agent' per robot (robots.count of them, --robot 0 to N-1) connected to --listen with the same scenario, --set and --run; it prints whom it still waits for. See the how-to 'One process per robot' for a loop that starts them."""
    from curvetrack.swarm.bus import check_endpoint
    from curvetrack.swarm.world import World, run_name

    say = (lambda _: None) if quiet else _say
    stem = Path(scenario).stem
    out_dir = str(Path("runs") / f"{stem}-swarm") if out is None else out
    try:
        check_endpoint(listen, "--listen")
        name = run or run_name(stem, unique=False)
        result, place = _execute(scenario, set_, out_dir, f"{stem} (world)", plots, report, quiet,
                                 world=lambda settings: World(settings, listen, name, pace, wait, echo=say,
                                                              filter_in=filter_in.value), force=force)
    except _user_errors() as error:
        _fail(str(error))
    _world_summary(result, place.network, out_dir, plots, report, quiet)


@app.command()
def agent(
    scenario: Annotated[str, typer.Argument(help="The world's scenario (TOML, or a shipped name), with the same --set.")],
    robot: Annotated[int, typer.Option("--robot", help="The robot this agent is (0-based).")],
    connect: Annotated[str, typer.Option("--connect", help="The world's Zenoh endpoint, e.g. tcp/127.0.0.1:7447.")],
    run: RunName = None, set_: Sets = [], pace: Pace = 0.0,
    wait: Annotated[float, typer.Option("--wait", min=0.1, help=(
        "Seconds to wait for the world to appear, and then for every other agent (one per robot) to say hello; "
        "past either the agent gives up (exit 2)."))] = 30.0,
    listen: Annotated[Optional[str], typer.Option("--listen", help="Endpoint for other agents to reach this one.",
                                                  show_default="tcp/<the world's host>:0")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")] = False,
) -> None:
    """One robot's agent of a swarm run: its part of Algorithm 4.1, over Zenoh, until the world stops.

    A run needs one agent per robot (--robot 0 to robots.count - 1), all with the world's scenario, --set and --run."""
    from curvetrack.swarm.agent import run_agent
    from curvetrack.swarm.bus import check_endpoint
    from curvetrack.swarm.world import run_name

    try:
        check_endpoint(connect, "--connect")
        settings = load_scenario(scenario, set_)
        report = run_agent(settings, robot, connect, run or run_name(Path(scenario).stem, unique=False), pace, wait,
                           listen=listen,
                           echo=(lambda _: None) if quiet else _say)
    except _user_errors() as error:
        _fail(str(error))
    if not quiet:
        echo(f"agent {robot}: {report['cycles']} cycles, {report['sent']} messages sent, {report['lost']} lost")


@app.command("report")
def report_command(
    directories: Annotated[List[Path], typer.Argument(help="Run directories (metrics.json, trajectory.npz) or sweep "
                                                      "directories (collisions.csv, results.csv).")],
    out: Annotated[Optional[str], typer.Option("--out", "-o", help="The HTML file to write (one directory only).",
                                               show_default="DIRECTORY/report.html")] = None,
    markdown: Annotated[bool, typer.Option("--markdown", help="Print the directories' tables as Markdown (runs: one "
                                           "row each, grouped by kind; sweeps: their configurations) instead.")] = False,
    max_size: Annotated[str, typer.Option("--max-size", help=(
        "A run's page at most this large, e.g. 20M: its player's frames are decimated to fit (refused if two "
        "frames do not)."))] = "20M",
) -> None:
    """A self-contained HTML page of each run (a player to watch it, its figures, metrics and scenario) or sweep (box plots, configurations, trials); it opens offline. With --markdown, their tables."""
    import curvetrack

    if out == "":
        _fail("--out: give a file name")
    if out is not None and len(directories) > 1:
        _fail("--out: give one directory with --out")
    from curvetrack.experiments.budget import parse_size
    from curvetrack.experiments.result import RunResult

    try:
        limit = parse_size(max_size)
    except ValueError as error:
        _fail(f"--max-size: {error}")
    try:
        results = [(directory, curvetrack.load(directory)) for directory in directories]
        if markdown:
            echo(curvetrack.markdown(results), lines=True)
            return
        for directory, result in results:
            target = Path(out) if out is not None else directory / "report.html"
            path = result.report(target, max_bytes=limit) if isinstance(result, RunResult) else result.report(target)
            echo(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")
    except _user_errors() as error:
        _fail(str(error))
    except OSError as error:  # a save that cannot complete: the page is written whole or not at all
        _unwritten(f"cannot write the report ({error.strerror or error}); a previous report.html is as it was")


@app.command("animate")
def animate_command(
    run_dir: Annotated[Path, typer.Argument(help="A run's output directory (metrics.json, trajectory.npz, scenario.json).")],
    out: Annotated[Optional[str], typer.Option("--out", "-o", help="The file to write: .mp4 or .gif.",
                                               show_default="RUN_DIR/animation.mp4")] = None,
    fps: Annotated[float, typer.Option("--fps", help="Frames per second of the video.")] = 20.0,
    speed: Annotated[float, typer.Option("--speed", help="Simulated seconds per second of video.")] = 1.0,
    colour: Annotated[str, typer.Option("--colour", help="Colour robots by 'distance' (to the curve) or 'theta' "
                                        "(theta_2).")] = "distance",
    links: Annotated[bool, typer.Option("--links/--no-links", help="Draw neighbour links within range.")] = True,
    max_frames: Annotated[int, typer.Option("--max-frames", min=1, help=(
        "Refuse an animation of more frames (the run's duration x fps / speed), estimated before drawing."))] = 20000,
) -> None:
    """An MP4 (or GIF) of a saved run: the curve, the robots with trails, links, the time and W(t), collisions marked; a 3-D view for quadrotors."""
    from curvetrack.experiments.budget import default_max_memory
    from curvetrack.experiments.result import RunResult
    from curvetrack.views.animate import animate, check_options

    if out == "":
        _fail("--out: give a file name")
    if colour not in ("distance", "theta"):
        _fail(f"--colour: {colour!r} is not 'distance' or 'theta'")
    target = Path(out) if out is not None else run_dir / "animation.mp4"
    with _saved_run(run_dir, "cannot write the animation"):
        check_options(target, fps, speed)
        result = RunResult.load(run_dir)
        with Progress("animate") as progress:
            path = animate(result, target, fps=fps, speed=speed, colour=colour, links=links, progress=progress,
                           max_frames=max_frames, max_memory=default_max_memory())
    echo(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB)")


@contextlib.contextmanager
def _saved_run(directory: Path, cannot_write: str):
    """Reading a saved run and writing from it (plot, animate): every failure is one line, exit
    2 — a refusal as it says, a run whose files load but do not fit together as damaged, a file
    that cannot be written."""
    try:
        yield
    except _user_errors() as error:
        _fail(str(error))
    except (KeyError, IndexError, TypeError, ValueError) as error:  # consistent shapes, inconsistent content
        _fail(f"{directory}: damaged run ({type(error).__name__}: {error})")
    except OSError as error:  # each file is written whole or not at all: the previous one stays
        _unwritten(f"{cannot_write} ({error.strerror or error})")


@app.command()
def plot(
    run_dir: Annotated[Path, typer.Argument(help="A run's output directory (with metrics.json, trajectory.npz, "
                                            "scenario.json).")],
) -> None:
    """Redraw the figures of a saved run and print its summary."""
    from curvetrack.experiments.result import RunResult

    with _saved_run(run_dir, f"{run_dir}: cannot write the figures"):
        result = RunResult.load(run_dir)
        paths = result.plot(run_dir)
    echo(result.summary())
    echo("redrew " + ", ".join(str(p) for p in paths))


@app.command()
def bench(
    as_json: Annotated[bool, typer.Option("--json", help="Print the full report as JSON instead of tables.")] = False,
    quick: Annotated[bool, typer.Option("--quick", help="A seconds-long smoke run with the same shape (figures "
                                        "meaningless).")] = False,
    contention: Annotated[bool, typer.Option("--contention", help=(
        "Instead: the 12-robot fast DMPC, a 1000-robot cycle and quad-8 with 0, 1 and 3 competing busy processes "
        "(started and stopped here), default threads vs one thread, and their ratio (about 2 minutes)."))] = False,
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Also write the report to this JSON file.")] = None,
) -> None:
    """Speed, measured side by side in one run: every backend on the recorded local problems of
    short DMPC runs (median / p95 per solve, ratio, largest relative cost gap); the quadrotor
    cascade's real-time factor for 1, 8 and 64 vehicles; DMPC time per cycle for 12, 100 and
    1000 robots. Takes about 1.5 minutes (Ipopt solves 24 000 recorded problems); runs anywhere
    (it uses the shipped scenarios)."""
    from curvetrack.storage import write_json_atomic
    from curvetrack.studies.bench import bench_report

    if out is not None:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            _fail(f"--out {out}: cannot create its directory ({error.strerror or error})")
        if out.is_dir():
            _fail(f"--out {out}: is a directory (give a file name)")
    say = (lambda _: None) if as_json else (lambda line: echo(line, err=True))
    report, text = bench_report(quick=quick, contention=contention, echo=say)
    if out is not None:
        write_json_atomic(out, report)
    echo(json.dumps(report, indent=2) if as_json else text, lines=True)


@example_app.command("admm")
def example_admm(
    rho: Annotated[float, typer.Option("--rho", min=1e-9, help="ADMM penalty (the dissertation shows 1 and 5).")] = 1.0,
    iterations: Annotated[int, typer.Option("--iterations", min=1, max=100000, help="ADMM iterations.")] = 20,
    as_json: Annotated[bool, typer.Option("--json", help="Print the final x_i, y_i and z, and the figure's path, as "
                                          "JSON.")] = False,
    out: Annotated[Path, typer.Option("--out", "-o", help="Where to draw the figure.")] = Path("runs/example-admm"),
) -> None:
    """The three-agent ADMM example of Sec. 2.6.1 (2.35)-(2.37), Figs. 2.7/2.8: prints the result and draws the figure into --out."""
    from curvetrack.admm.example import plot_admm_example, run_admm_example
    from curvetrack.storage import prepare_output

    try:
        prepare_output(out)
    except _user_errors() as error:
        _fail(str(error))
    result = run_admm_example(rho=rho, iterations=iterations)
    figure = out / f"admm-rho{rho:g}.png"
    plot_admm_example(result, figure)
    info = result.to_json()
    if as_json:
        echo(json.dumps({**info, "figure": str(figure)}, indent=2), lines=True)
        return
    echo(f"rho = {rho:g}, {iterations} iterations: z = ({info['z'][0]:.5f}, {info['z'][1]:.5f}), "
               f"true optimum (3.4, 3.2), |z - x*| = {info['error_z']:.2e}")
    echo(f"figure: {figure}")


def one_line_usage_error(error: BaseException) -> Optional[str]:
    """A malformed command line (click's usage errors) as one line, None for anything else; the
    bare ``curvetrack`` prints the help instead."""
    from typer._click import exceptions as click_errors

    if isinstance(error, click_errors.NoArgsIsHelpError):
        echo(error.ctx.get_help() if error.ctx is not None else "curvetrack --help", lines=True)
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
        echo("curvetrack: interrupted", err=True)
        sys.exit(130)
    except Exception as error:  # noqa: BLE001 - the last resort: never a traceback for a user
        message = one_line_usage_error(error)
        if message is not None:
            echo(f"curvetrack: error: {message}", err=True)
            sys.exit(2)
        if os.environ.get("CURVETRACK_DEBUG"):
            raise
        if isinstance(error, _user_errors()):
            echo(f"curvetrack: error: {error}", err=True)
            sys.exit(2)
        first = (str(error).strip().splitlines() or [""])[0]
        echo(f"curvetrack: internal error: {type(error).__name__}: {first} "
                   "(please report it; CURVETRACK_DEBUG=1 shows the traceback)", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":  # pragma: no cover
    main()
