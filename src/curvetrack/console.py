"""The terminal side of the command line: what reaches the terminal (:func:`printable`), a
progress bar for long runs, and what Ctrl-C does in each phase of a run (:class:`Interrupts`)."""

from __future__ import annotations

import sys

import typer

from curvetrack.params import escaped, is_control

__all__ = ["Progress", "Interrupts", "printable", "echo"]


def printable(text: str, lines: bool = True) -> str:
    """``text`` with every control character (C0 and C1, DEL, the bidirectional overrides) shown
    as its escape, so that a name, a label, a key or a path from a user or a shared run directory
    cannot drive the terminal (retitle it, colour it, move the cursor) nor, with ``lines`` False,
    print a line of its own; ``lines``: line breaks kept (text of several lines of ours)."""
    keep = "\n" if lines else ""
    return "".join(escaped(char) if is_control(char) and char not in keep else char for char in str(text))


def echo(text: str = "", err: bool = False, lines: bool = False) -> None:
    """typer.echo of :func:`printable` text: one line (a path or a name with a line break in it
    shows it as "\\n"), or ``lines`` for text of several lines of ours (tables, JSON, help)."""
    typer.echo(printable(text, lines=lines), err=err)


class Progress:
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
                TextColumn("{task.description}", markup=False),  # a label is text, not rich markup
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
            self._task = self._bar.add_task(printable(self.label, lines=False), total=total)
        self._bar.update(self._task, completed=done)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


class Interrupts:
    """Ctrl-C (SIGINT) and SIGTERM (a scheduler's or ``kill``'s polite stop) during a run, by phase:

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
            self._previous_term = signal.getsignal(signal.SIGTERM)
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
                signal.signal(signal.SIGTERM, self._handle)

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
            signal.signal(signal.SIGTERM, self._previous_term if self._previous_term is not None else signal.SIG_DFL)
        return False
