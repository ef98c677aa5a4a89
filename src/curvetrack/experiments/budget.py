"""What a run will cost, estimated from its settings before anything is built.

A scenario can ask for more than any machine has: a 1e9 s run, 100 000 quadrotors, a
centralized problem over a thousand robots. Each kind estimates the memory its run will hold
at its peak (the recorded trajectories, the solve log, the built problems) and a rough wall
time, from the settings alone; the CLI refuses a run whose memory estimate exceeds
``--max-memory`` (default: 3/4 of the memory available now) or whose time estimate exceeds
``--max-time`` (default: no limit), naming the key that drives it and the estimate. The
constants below were measured on the development machine (docs/reference/limits.md); the memory
estimates are within a factor of about two, the time estimates within a factor of about five.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass

__all__ = ["Budget", "parse_size", "format_size", "available_memory", "default_max_memory", "check_budget",
           "BudgetError"]


class BudgetError(ValueError):
    """A run that would exceed a limit; ``str(error)`` is one line naming the key and the estimate."""


@dataclass(frozen=True)
class Budget:
    """Peak memory [bytes] and wall time [s] a run is expected to need, and the settings that
    drive each (dotted keys, for the refusal)."""

    memory_bytes: float
    seconds: float
    memory_keys: str
    time_keys: str


_UNITS = {"": 1, "B": 1, "K": 2**10, "KB": 2**10, "KIB": 2**10, "M": 2**20, "MB": 2**20, "MIB": 2**20,
          "G": 2**30, "GB": 2**30, "GIB": 2**30, "T": 2**40, "TB": 2**40, "TIB": 2**40}


def parse_size(text: str) -> int:
    """"8G", "512MB", "1.5GiB", "1000000" -> bytes; ValueError with the rule otherwise."""
    match = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*([A-Za-z]*)\s*", str(text))
    if not match or match.group(2).upper() not in _UNITS:
        raise ValueError(f"{text!r} is not a size (e.g. 8G, 512M, 1.5GiB)")
    value = float(match.group(1)) * _UNITS[match.group(2).upper()]
    if not value > 0:
        raise ValueError(f"{text!r}: must be positive")
    return int(value)


def format_size(size: float) -> str:
    for unit, scale in (("TB", 2**40), ("GB", 2**30), ("MB", 2**20), ("kB", 2**10)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size:.0f} B"


def available_memory() -> int:
    """The memory available now (MemAvailable of /proc/meminfo), else the physical memory."""
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 8 * 2**30


def default_max_memory() -> int:
    return int(0.75 * available_memory())


def format_time(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.2g} s"
    if seconds < 7200:
        return f"{seconds / 60:.3g} min"
    if seconds < 86400 * 3:
        return f"{seconds / 3600:.3g} h"
    return f"{seconds / 86400:.3g} days"


def check_budget(budget: Budget, max_memory: float | None = None, max_time: float | None = None) -> None:
    """:class:`BudgetError` if the estimate exceeds a limit (``max_memory`` None: the default)."""
    limit = default_max_memory() if max_memory is None else max_memory
    if budget.memory_bytes > limit:
        raise BudgetError(f"{budget.memory_keys}: the run would need about {format_size(budget.memory_bytes)} of memory, "
                          f"over the limit of {format_size(limit)} (--max-memory)")
    if max_time is not None and budget.seconds > max_time:
        raise BudgetError(f"{budget.time_keys}: the run would take about {format_time(budget.seconds)}, over the "
                          f"limit of {format_time(max_time)} (--max-time)")
