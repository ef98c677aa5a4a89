"""A run's figures drawn by several processes at once (issue 29: quad-8's three figures in 0.5 s).

Matplotlib draws in Python, holding the interpreter lock, so threads do not draw two figures at
once; forked processes do. :func:`draw_figures` hands a list of figures (each a path and the
function that writes it) to this process and to forked children, which take the next figure from
one queue (a pipe of figure numbers, the costliest first) until none is left, and report each one
written. Whatever a child did not report (it failed, died or hung past the deadline) this process
draws itself afterwards, so the files, their bytes and any error are the ones drawing them here in
order would give (``tests/test_figures_parallel.py``).

Forking is used only where it is the system's own way to start a process (Linux); elsewhere, with
one CPU, one figure, or ``CURVETRACK_FIGURE_PROCESSES=1``, the figures are drawn here in order.
"""

from __future__ import annotations

import os
import select
import signal
import sys
import time
import warnings
from pathlib import Path
from typing import Callable, Optional, Sequence

from curvetrack.codegen import usable_cores

__all__ = ["Figure", "draw_figures", "figure_processes", "PROCESSES_VARIABLE"]

PROCESSES_VARIABLE = "CURVETRACK_FIGURE_PROCESSES"
PATIENCE_S = 30.0  # at least this long for the children once this process has drawn its share
PATIENCE_FACTOR = 10.0  # ... or this many times its own drawing time, whichever is longer

Figure = tuple[Path, Callable[[Path], Path], float]  # where, what writes it there, its relative cost


def figure_processes(figures: int) -> int:
    """How many processes draw ``figures`` figures: ``CURVETRACK_FIGURE_PROCESSES`` if it is set
    (a whole number, at least 1), otherwise the CPUs this process may run on; never more than
    the figures, and 1 where processes are not forked (not Linux)."""
    text = os.environ.get(PROCESSES_VARIABLE, "").strip()
    if text:
        try:
            wanted = int(text)
        except ValueError:
            wanted = 0
        if wanted < 1:
            raise ValueError(f"{PROCESSES_VARIABLE}: expected a whole number of at least 1, got {text!r}")
    else:
        wanted = usable_cores()
    return max(1, min(wanted, figures)) if _forks() else 1


def _forks() -> bool:
    return sys.platform.startswith("linux") and hasattr(os, "fork")


def draw_figures(figures: Sequence[Figure], processes: Optional[int] = None,
                 patience_s: Optional[float] = None) -> list[Path]:
    """Write every figure (``draw(path)``) and return their paths in the order given; with
    ``processes`` (default :func:`figure_processes`) of them drawing at once, this one included.
    ``patience_s``: how long to wait for the children once this process has no figure left to
    take (default the longer of 30 s and ten times what this process spent drawing)."""
    figures = list(figures)
    paths = [Path(path) for path, _, _ in figures]
    if processes is None:
        processes = figure_processes(len(figures))
    elif not _forks():
        processes = 1
    processes = max(1, min(int(processes), len(figures)))
    if processes == 1 or len(figures) > 255:
        for path, (_, draw, _) in zip(paths, figures):
            draw(path)
        return paths
    order = sorted(range(len(figures)), key=lambda k: -figures[k][2])  # the costliest first; stable
    queue_read, queue_write = os.pipe()
    os.write(queue_write, bytes(order))  # far less than a pipe holds
    os.close(queue_write)  # an empty queue then reads as the end
    os.set_blocking(queue_read, False)
    done_read, done_write = os.pipe()
    sys.stdout.flush()  # what is buffered here is written once, not once more by a child
    sys.stderr.flush()
    children, drawn, deadline = [], set(), None
    try:
        for _ in range(processes - 1):
            # Python >= 3.12 warns of forking a process with threads (a child may find a lock
            # held): the children only draw, and one that hangs is ended and its figure drawn here
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)
                try:
                    pid = os.fork()
                except OSError:  # no process to be had (a limit): fewer children, or none
                    break
            if pid == 0:
                _child(figures, paths, queue_read, done_read, done_write)
            children.append(pid)
        os.close(done_write)
        done_write = -1
        began = time.perf_counter()
        while (k := _take(queue_read)) is not None:
            figures[k][1](paths[k])
            drawn.add(k)
        own = time.perf_counter() - began
        deadline = time.monotonic() + (max(PATIENCE_S, PATIENCE_FACTOR * own) if patience_s is None else patience_s)
        drawn |= _reported(done_read, deadline)
    finally:  # also when a figure here failed: the children finish (or are ended), none is left behind
        if done_write >= 0:
            os.close(done_write)
        if deadline is None:
            deadline = time.monotonic() + (PATIENCE_S if patience_s is None else patience_s)
        _end(children, deadline)
        os.close(queue_read)
        os.close(done_read)
    for k in range(len(figures)):  # what no child reported: drawn here, as without children
        if k not in drawn:
            figures[k][1](paths[k])
    return paths


def _take(queue: int) -> Optional[int]:
    """The next figure's number from the queue (one byte: a pipe's reads of it are atomic), or None."""
    try:
        taken = os.read(queue, 1)
    except BlockingIOError:
        return None
    return taken[0] if taken else None


def _child(figures: list, paths: list, queue: int, done_read: int, done_write: int) -> None:
    """A forked child: draws from the queue until it is empty, reporting each figure written; never returns."""
    code = 1
    try:
        # the streams themselves: a progress bar's proxies (rich's) take a lock that its refresh
        # thread, which the fork did not copy, may have held at the fork
        sys.stdout = sys.__stdout__ if sys.__stdout__ is not None else sys.stdout
        sys.stderr = sys.__stderr__ if sys.__stderr__ is not None else sys.stderr
        os.close(done_read)
        while (k := _take(queue)) is not None:
            figures[k][1](paths[k])
            os.write(done_write, bytes([k]))
        code = 0
    except BaseException:  # noqa: BLE001 - the parent draws what was not reported and meets the error itself
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _reported(done: int, deadline: float) -> set[int]:
    """The figures the children reported, read until every child has closed its end or ``deadline``."""
    reported: set[int] = set()
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([done], [], [], left)
        if not ready:
            break
        chunk = os.read(done, 256)
        if not chunk:
            break
        reported.update(chunk)
    return reported


def _end(children: list[int], deadline: float) -> None:
    """Every child reaped: waited for until ``deadline``, then killed (they are this process's own)."""
    for pid in children:
        while True:
            finished, _ = os.waitpid(pid, os.WNOHANG)
            if finished:
                break
            if time.monotonic() >= deadline:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                break
            time.sleep(0.005)
