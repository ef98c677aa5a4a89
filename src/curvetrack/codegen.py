"""How the symbolic blocks are evaluated fast: mapped over robots, or generated C compiled once.

Every physical block (a law, a plant, a controller) is written once, as a CasADi function of
one robot. Two ways evaluate it for N robots:

- :class:`Mapped`: CasADi's ``map`` over a leading robots axis, run by CasADi's virtual
  machine; needs no compiler.
- :func:`compile_library`: the function's generated C plus hand-written drivers, compiled by
  the machine's C compiler into a shared library. Libraries are keyed by the SHA-256 of
  everything that goes into them (sources, compiler, flags), so a changed model or driver
  rebuilds and an unchanged one loads in microseconds; concurrent builders agree through an
  atomic rename. Every failure (no compiler, a missing or unreadable source, an unwritable
  cache) is a :class:`CompileError`, which callers turn into the mapped fallback or a
  one-line refusal.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["CompileError", "Mapped", "cache_dir", "compile_library", "default_threads", "threads_fixed",
           "threads_for", "FreeCores", "require_compiler", "joint_cse"]

FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-fopenmp")
KERNEL_HEADER = Path(__file__).with_name("kernel.h")  # what every driver includes (#include "kernel.h")


class CompileError(RuntimeError):
    """The C compiler is missing or failed, or a source or the cache could not be used."""


class Mapped:
    """A CasADi function of one robot, evaluated for N robots in one call (no compiler).

    Inputs are (N, k) arrays, one row per robot, or (k,) vectors shared by all robots;
    outputs are (N, m) arrays. The mapped function is built once per N.
    """

    def __init__(self, function: ca.Function):
        self.function = function
        self._maps: dict[int, ca.Function] = {}

    def __call__(self, *inputs) -> tuple[np.ndarray, ...]:
        arrays = [np.asarray(value, dtype=float) for value in inputs]
        count = next((a.shape[0] for a in arrays if a.ndim == 2), 1)
        if count not in self._maps:
            self._maps[count] = self.function.map(count)
        columns = [a.T if a.ndim == 2 else a.reshape(-1, 1) for a in arrays]
        with np.errstate(all="ignore"):
            outputs = self._maps[count](*columns)
        if not isinstance(outputs, (list, tuple)):
            outputs = (outputs,)
        return tuple(np.asarray(out).T for out in outputs)


def joint_cse(outputs: list) -> list:
    """Common subexpressions eliminated over all ``outputs`` (SX) at once, so that what two
    outputs share is computed once (``ca.cse`` per output would give each its own copy)."""
    sizes = [o.numel() for o in outputs]
    joined = ca.cse(ca.vertcat(*[ca.vec(o) for o in outputs]))
    parts = ca.vertsplit(joined, list(np.cumsum([0, *sizes])))
    return [ca.reshape(part, o.shape) for part, o in zip(parts, outputs)]


def cache_dir() -> Path:
    """Where compiled libraries live: $CURVETRACK_CACHE, else ~/.cache/curvetrack/kernels."""
    root = os.environ.get("CURVETRACK_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "curvetrack" / "kernels"


def threads_fixed() -> bool:
    """Whether the user fixed the thread count ($CURVETRACK_THREADS): then it is used as given."""
    value = os.environ.get("CURVETRACK_THREADS")
    return value is not None and value.strip().isdigit() and int(value) > 0


def default_threads() -> int:
    """OpenMP threads for the compiled kernels at most: $CURVETRACK_THREADS, else min(2, usable
    cores); a call uses no more than the cores other processes leave free (:func:`threads_for`)."""
    if threads_fixed():
        return int(os.environ["CURVETRACK_THREADS"])
    return max(1, min(2, _usable_cores()))


class FreeCores:
    """How many cores other processes leave free, from the machine's CPU time (/proc/stat)
    minus this process's own (``os.times``), over the last ``interval`` seconds or more.

    A parallel region of the compiled kernels waits for its slowest thread; on a machine whose
    other processes take the cores, a thread of ours is descheduled for a whole time slice and
    every region waits for it (measured: 3-5x slower than one thread with one to three busy
    processes on two cores). The kernels therefore ask, per call, for as many threads as there
    are cores free, at least one (:func:`threads_for`). Re-read at most every ``interval``
    seconds (the first time after ``first``), so a change of load is followed within a fraction
    of a second; where /proc/stat cannot be read, every core counts as free."""

    def __init__(self, interval: float = 0.1, first: float = 0.03):
        self.interval = interval
        self.cores = _usable_cores()
        self._last = self._sample()
        self._wait = first  # the first reading comes sooner (3 ticks of 10 ms per core)
        self._free = 1.0  # until then: one thread, the safe choice

    @staticmethod
    def _sample():
        try:
            with open("/proc/stat", encoding="ascii") as handle:
                fields = [int(v) for v in handle.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
        own = os.times()
        return time.monotonic(), sum(fields[:8]), idle, own.user + own.system

    def free(self) -> float:
        """Cores' worth of CPU not used by other processes lately."""
        now = time.monotonic()
        if self._last is None:
            return float(self.cores)
        if now - self._last[0] >= self._wait:
            self._wait = self.interval
            sample = self._sample()
            if sample is None:
                return float(self.cores)
            wall = sample[0] - self._last[0]
            busy = (sample[1] - self._last[1] - (sample[2] - self._last[2])) / _TICKS  # all processes, s
            others = max(0.0, busy - (sample[3] - self._last[3])) / wall
            self._free = max(0.0, self.cores - others)
            self._last = sample
        return self._free


_TICKS = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
_FREE: FreeCores | None = None


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def threads_for(threads: int) -> int:
    """The threads for the next call of a compiled kernel: ``threads`` at most, no more than the
    cores other processes leave free (:class:`FreeCores`; at least one); exactly ``threads`` when
    the user fixed them ($CURVETRACK_THREADS)."""
    global _FREE
    if threads <= 1 or threads_fixed():
        return threads
    if _FREE is None:
        _FREE = FreeCores()
    return max(1, min(threads, int(_FREE.free() + 0.25)))


def require_compiler() -> str:
    """The C compiler to use ($CC, cc or gcc); :class:`CompileError` if there is none."""
    for candidate in (os.environ.get("CC"), "cc", "gcc"):
        if candidate and shutil.which(candidate):
            return candidate
    raise CompileError("compiled kernels need a C compiler: install gcc or set CC")


def compile_library(prefix: str, functions: list[ca.Function], sources: tuple[Path, ...] = ()) -> Path:
    """C for ``functions`` (CasADi code generation) plus ``sources``, compiled into one library."""
    try:
        texts = [Path(source).read_text(encoding="utf-8") for source in (*sources, KERNEL_HEADER)]
    except OSError as error:  # e.g. an install that left out a C source
        raise CompileError(f"cannot read the C source of {prefix}: {error}") from None
    generator = ca.CodeGenerator(f"{prefix}_model.c", {"with_header": False, "casadi_int": "long long int"})
    for function in functions:
        generator.add(function)
    model = generator.dump()
    compiler = require_compiler()
    digest = hashlib.sha256("\0".join([model, *texts, compiler, *FLAGS]).encode()).hexdigest()[:24]
    target = cache_dir() / f"{prefix}_{digest}.so"
    if target.exists():
        return target
    try:
        return _build(target, model, sources, compiler, prefix)
    except OSError as error:  # an unwritable cache, a full disk
        raise CompileError(f"cannot build {prefix} in {target.parent}: {error} (set CURVETRACK_CACHE)") from None


def _build(target: Path, model: str, sources: tuple[Path, ...], compiler: str, prefix: str) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as work:
        source = Path(work) / f"{prefix}_model.c"
        source.write_text(model)
        built = Path(work) / target.name
        command = [compiler, *FLAGS, f"-I{KERNEL_HEADER.parent}", str(source), *map(str, sources), "-o", str(built),
                   "-lm"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["(no output)"])[0]
            raise CompileError(f"compiling {prefix} failed: {first}")
        os.replace(built, target)  # atomic: concurrent builders of one library agree
    return target
