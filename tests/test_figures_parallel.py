"""A run's figures drawn by forked processes (curvetrack.views.parallel): the same files, byte for
byte, as drawing them in one process in order; every figure written, once, when a child fails,
dies or hangs; nothing printed twice; no child left behind."""

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import curvetrack as ct
from curvetrack.cli import app
from curvetrack.views import parallel
from curvetrack.views.parallel import draw_figures, figure_processes

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not parallel._forks(), reason="figures are forked only on Linux")
WAIT_S = 30.0  # bounded waits: a broken queue fails the test instead of hanging it


def _saved_run(tmp_path, scenario: str, *overrides: str):
    out = tmp_path / scenario
    settings = [item for value in overrides for item in ("--set", value)]
    result = CliRunner().invoke(app, ["run", str(ROOT / "scenarios" / f"{scenario}.toml"), "--out", str(out),
                                      "--no-plots", "--no-report", "-q", *settings])
    assert result.exit_code == 0, result.output
    return ct.load(out)


@pytest.mark.parametrize("scenario, overrides", [("quad-8", ("duration=2.0",)),
                                                 ("quad-figure-eight", ("duration=2.0",)),
                                                 ("dmpc-distributed-small", ("duration=1.0",))])
def test_figures_drawn_apart_are_the_bytes_drawn_here_in_order(tmp_path, scenario, overrides):
    run = _saved_run(tmp_path, scenario, *overrides)
    here, apart = tmp_path / "here", tmp_path / "apart"
    here.mkdir(), apart.mkdir()
    alone = run.plot(here, processes=1)
    together = run.plot(apart, processes=3)
    assert [p.name for p in together] == [p.name for p in alone] and len(alone) >= 3
    assert [p.parent for p in together] == [apart] * len(alone)
    for path in alone:
        assert (apart / path.name).read_bytes() == path.read_bytes(), path.name
    assert sorted(p.name for p in apart.iterdir()) == sorted(p.name for p in alone)  # no temporary left


def _log(folder: Path) -> list[tuple[str, str, int]]:
    path = folder / "log"
    return [(line.split()[0], line.split()[1], int(line.split()[2])) for line in path.read_text().splitlines()] if path.exists() else []


def _note(folder: Path, what: str, name: str) -> None:
    descriptor = os.open(folder / "log", os.O_WRONLY | os.O_APPEND | os.O_CREAT)  # one write: whole lines
    try:
        os.write(descriptor, f"{what} {name} {os.getpid()}\n".encode())
    finally:
        os.close(descriptor)


def _until(condition) -> None:
    ends = time.monotonic() + WAIT_S
    while not condition():
        assert time.monotonic() < ends, "no child took a figure"
        time.sleep(0.01)


def _figures(folder: Path, count: int, in_child=None):
    """``count`` figures that write the PID that drew them. The parent does not finish a figure until
    a child has taken one (so a child takes one whatever the scheduling); ``in_child(name)`` runs
    in a child after it noted its figure as taken."""
    parent = os.getpid()

    def draw(path: Path) -> Path:
        _note(folder, "took", path.name)
        if os.getpid() == parent:
            _until(lambda: any(pid != parent for what, _, pid in _log(folder) if what == "took"))
        elif in_child is not None:
            in_child(path.name)
        path.write_text(str(os.getpid()))
        _note(folder, "wrote", path.name)
        return path

    return [(folder / f"f{k}.png", draw, float(k % 3)) for k in range(count)]


def _reaped(folder: Path) -> None:
    for pid in {pid for _, _, pid in _log(folder)} - {os.getpid()}:
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)


def test_children_take_figures_from_one_queue_and_each_is_written_once(tmp_path):
    figures = _figures(tmp_path, 7)
    paths = draw_figures(figures, processes=3)
    assert paths == [path for path, _, _ in figures]
    written = [name for what, name, _ in _log(tmp_path) if what == "wrote"]
    assert sorted(written) == sorted(p.name for p in paths)  # all, each once
    drawers = {int(p.read_text()) for p in paths}
    assert drawers - {os.getpid()}, "a child drew none"
    _reaped(tmp_path)


@pytest.mark.parametrize("failure", ["dies", "raises"])
def test_what_a_failed_child_took_is_drawn_here(tmp_path, failure):
    def in_child(name):
        if failure == "dies":
            os._exit(9)
        raise RuntimeError("a child's figure failed")

    paths = draw_figures(_figures(tmp_path, 4, in_child), processes=2)
    assert all(int(p.read_text()) == os.getpid() for p in paths)  # the child wrote none
    assert any(what == "took" and pid != os.getpid() for what, _, pid in _log(tmp_path))
    _reaped(tmp_path)


def test_a_hung_child_is_ended_and_its_figure_drawn_here(tmp_path):
    began = time.monotonic()
    paths = draw_figures(_figures(tmp_path, 3, lambda name: time.sleep(3 * WAIT_S)), processes=2, patience_s=0.5)
    assert time.monotonic() - began < WAIT_S
    assert all(int(p.read_text()) == os.getpid() for p in paths)
    _reaped(tmp_path)


def test_an_error_in_every_process_is_raised_here_and_no_child_is_left(tmp_path):
    def draw(path):
        _note(tmp_path, "took", path.name)
        raise ValueError(f"cannot draw {path.name}")

    with pytest.raises(ValueError, match="cannot draw"):
        draw_figures([(tmp_path / f"f{k}.png", draw, 1.0) for k in range(4)], processes=2)
    _reaped(tmp_path)
    assert not list(tmp_path.glob("*.png"))


def test_one_process_draws_here_in_order_without_forking(tmp_path, monkeypatch):
    def no_fork():
        raise AssertionError("forked")

    monkeypatch.setattr(os, "fork", no_fork)
    order = []
    figures = [(tmp_path / f"f{k}.png", lambda p: order.append(p.name), float(k)) for k in range(3)]
    draw_figures(figures, processes=1)
    draw_figures(figures[:1])  # one figure: no child whatever the CPUs
    monkeypatch.setenv(parallel.PROCESSES_VARIABLE, "1")
    draw_figures(figures)
    assert order == ["f0.png", "f1.png", "f2.png", "f0.png", "f0.png", "f1.png", "f2.png"]


def test_the_processes_variable_is_checked(monkeypatch):
    monkeypatch.delenv(parallel.PROCESSES_VARIABLE, raising=False)
    assert 1 <= figure_processes(3) <= min(3, len(os.sched_getaffinity(0)))
    monkeypatch.setenv(parallel.PROCESSES_VARIABLE, "2")
    assert figure_processes(3) == 2 and figure_processes(1) == 1
    for bad in ("0", "-1", "two", "1.5"):
        monkeypatch.setenv(parallel.PROCESSES_VARIABLE, bad)
        with pytest.raises(ValueError, match=f"{parallel.PROCESSES_VARIABLE}: expected a whole number"):
            figure_processes(3)


def test_nothing_buffered_before_the_fork_is_written_twice(tmp_path):
    script = ("import sys\nfrom pathlib import Path\nfrom curvetrack.views.parallel import draw_figures\n"
              "print('before', end='')\nsys.stderr.write('warned')\n"
              f"folder = Path({str(tmp_path)!r})\n"
              "draw_figures([(folder / f'f{k}', lambda p: p.write_text('x'), 1.0) for k in range(4)], processes=2)\n"
              "print(' after')\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "before after\n" and done.stderr == "warned"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f0", "f1", "f2", "f3"]


def test_a_fork_refused_by_the_system_leaves_the_figures_to_this_process(tmp_path, monkeypatch):
    def refused():
        raise BlockingIOError(11, "Resource temporarily unavailable")

    monkeypatch.setattr(os, "fork", refused)
    figures = [(tmp_path / f"f{k}.png", lambda p: p.write_text(str(os.getpid())), 1.0) for k in range(3)]
    assert draw_figures(figures, processes=3) == [path for path, _, _ in figures]
    assert all(path.read_text() == str(os.getpid()) for path, _, _ in figures)


def test_a_child_writes_to_the_streams_themselves_not_to_a_locked_proxy(tmp_path, monkeypatch):
    """A progress bar's proxy of stderr takes a lock its refresh thread may hold at the fork; the
    thread is not in the child, so the lock would never be released there."""
    import threading

    held, release = threading.Lock(), threading.Event()

    class Proxy:  # as rich's FileProxy: every write under the console's lock
        def write(self, text):
            with held:
                return sys.__stderr__.write(text)

        def flush(self):
            pass

    holder = threading.Thread(target=lambda: (held.acquire(), release.wait(WAIT_S), held.release()))
    holder.start()
    monkeypatch.setattr(sys, "stderr", Proxy())
    try:
        _until(held.locked)
        began = time.monotonic()
        paths = draw_figures(_figures(tmp_path, 3, lambda name: print(f"warning from {name}", file=sys.stderr)),
                             processes=2, patience_s=WAIT_S)
    finally:
        release.set()
        holder.join()
    assert time.monotonic() - began < WAIT_S
    assert any(int(p.read_text()) != os.getpid() for p in paths)  # what the child took, it drew
    _reaped(tmp_path)
