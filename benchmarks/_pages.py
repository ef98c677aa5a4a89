"""Where the benchmark scripts put their results for the documentation.

A script run with ``--docs`` writes what it prints (Markdown tables, the figures' lines) to
``docs/_generated/<name>.md`` as well as to the terminal; the documentation's pages include
those files (``--8<-- "<name>.md"``), so a results table is the output of the script that
measured it, dated, and never pasted by hand.
"""

from __future__ import annotations

import contextlib
import datetime
import io
import os
import platform
import sys
from pathlib import Path
from typing import Iterator

ROOT = Path(__file__).resolve().parents[1]
GENERATED = ROOT / "docs" / "_generated"
IMAGES = ROOT / "docs" / "img"


def machine() -> str:
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if line.startswith("model name"))
    except (OSError, StopIteration):
        cpu = platform.machine()
    return f"{cpu}, {os.cpu_count()} CPUs, Python {platform.python_version()}"


class _Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, text: str) -> int:
        for stream in self.streams:
            stream.write(text)
        return len(text)

    def flush(self) -> None:
        for stream in self.streams:
            stream.flush()


@contextlib.contextmanager
def published(name: str, enabled: bool, text: bool = False) -> Iterator[None]:
    """Print as usual; with ``enabled``, also write what was printed to docs/_generated/NAME.md
    (``text``: as a block of plain text, for output that is not Markdown)."""
    if not enabled:
        yield
        return
    captured = io.StringIO()
    terminal = sys.stdout
    sys.stdout = _Tee(terminal, captured)
    try:
        yield
    finally:
        sys.stdout = terminal
    command = "python " + " ".join([Path(sys.argv[0]).relative_to(ROOT).as_posix() if Path(sys.argv[0]).is_absolute()
                                    else sys.argv[0], *sys.argv[1:]])
    today = datetime.date.today().isoformat()
    GENERATED.mkdir(parents=True, exist_ok=True)
    target = GENERATED / f"{name}.md"
    body = captured.getvalue().strip()
    body = f"```text\n{body}\n```" if text else body
    target.write_text(f"<!-- written by `{command}` on {today}: edit the script, not this file -->\n\n"
                      f"*Measured with `{command}` on {today} ({machine()}).*\n\n{body}\n", encoding="utf-8")
    print(f"wrote {target.relative_to(ROOT)}")
