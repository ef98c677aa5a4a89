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
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["CompileError", "Mapped", "cache_dir", "compile_library", "default_threads", "threads_fixed", "usable_cores",
           "threads_for", "FreeCores", "require_compiler", "joint_cse", "shared_reciprocals"]

FLAGS = ("-O3", "-fno-math-errno", "-fno-semantic-interposition", "-shared", "-fPIC", "-std=c99", "-fopenmp")
# For the processor the library is built on (its vector units: the cascade's controller and plant
# 30 % faster: CURVETRACK_THREADS=1 benchmarks/cascade_breakdown.py with and without
# CURVETRACK_PORTABLE=1), with no fused multiply-add, so every operation rounds as the portable
# build's does. The cache key holds the processor (:func:`_processor`); a compiler that does not
# know -march=native builds with FLAGS alone. $CURVETRACK_PORTABLE=1: FLAGS alone.
HOST_FLAGS = ("-march=native", "-ffp-contract=off")
KERNEL_HEADER = Path(__file__).with_name("kernel.h")  # what every driver includes (#include "kernel.h")


class CompileError(RuntimeError):
    """The C compiler is missing or failed, or a source or the cache could not be used."""


class Mapped:
    """A CasADi function of one robot, evaluated for N robots in one call (no compiler).

    Inputs are (N, k) arrays, one row per robot, or (k,) vectors shared by all robots;
    outputs are (N, m) arrays. The mapped function is built once per N, with buffers that CasADi
    reads and writes in place (``Function.buffer``: a row-major (N, k) array is the column-major
    (k, N) matrix the map takes), so a call copies its arguments in and its results out and
    converts nothing (a fraction of a call through CasADi's matrices: ``benchmarks/outputs.py``).
    """

    KEEP = 16  # robot counts whose map and buffers are kept
    CHUNK = 4096  # more rows than this are evaluated in chunks of this many

    def __init__(self, function: ca.Function):
        self.function = function
        self._maps: dict[int, tuple] = {}
        self._lock = threading.Lock()  # the buffers of a count are shared: one call at a time
        self._dense = None  # the function with dense inputs and outputs (what the buffers hold)

    def _entry(self, count: int) -> tuple:
        entry = self._maps.get(count)
        if entry is None:
            if self._dense is None:
                f = self.function
                symbols = [(ca.SX if f.is_a("SXFunction") else ca.MX).sym(f.name_in(i), f.size_in(i))
                           for i in range(f.n_in())]
                outputs = f.call(symbols)
                self._dense = ca.Function(f.name(), symbols, [ca.densify(o) for o in outputs])
            mapped = self._dense.map(count)
            inputs = [np.zeros((count, self._dense.numel_in(i))) for i in range(self._dense.n_in())]
            outputs = [np.zeros((count, self._dense.numel_out(i))) for i in range(self._dense.n_out())]
            buffer, trigger = mapped.buffer()
            for i, array in enumerate(inputs):
                buffer.set_arg(i, memoryview(array))
            for i, array in enumerate(outputs):
                buffer.set_res(i, memoryview(array))
            if len(self._maps) >= self.KEEP:  # the oldest count's map and buffers go
                self._maps.pop(next(iter(self._maps)))
            entry = self._maps[count] = (mapped, buffer, trigger, inputs, outputs)
        return entry

    def __call__(self, *inputs) -> tuple[np.ndarray, ...]:
        arrays = [np.asarray(value, dtype=float) for value in inputs]
        count = next((a.shape[0] for a in arrays if a.ndim == 2), 1)
        if count == 0:  # no robots: no rows (a map of none cannot be built)
            f = self.function
            return tuple(np.zeros((0, f.numel_out(i))) for i in range(f.n_out()))
        if count <= self.CHUNK:
            return self._evaluate(count, arrays)
        # Many rows (a drawing grid, a whole trace): in chunks through one map of CHUNK rows, the
        # last one padded with copies of its last row (building a map of 90,000 rows took longer
        # than evaluating it).
        results = None
        for start in range(0, count, self.CHUNK):
            stop = min(start + self.CHUNK, count)
            rows = [a[start:stop].reshape(stop - start, -1) if a.ndim == 2 else a for a in arrays]
            if stop - start < self.CHUNK:
                rows = [np.pad(r, ((0, self.CHUNK - len(r)), (0, 0)), mode="edge") if r.ndim == 2 else r for r in rows]
            part = self._evaluate(self.CHUNK, rows)
            if results is None:  # laid out as one call's results are (see _evaluate)
                results = tuple(np.empty((count, out.shape[1]), order="F") for out in part)
            for result, out in zip(results, part):
                result[start:stop] = out[: stop - start]
        return results

    def _evaluate(self, count: int, arrays: list) -> tuple[np.ndarray, ...]:
        with self._lock:
            _, _, trigger, buffers, outputs = self._entry(count)
            for buffer, array in zip(buffers, arrays):
                np.copyto(buffer, array.reshape(count, -1) if array.ndim == 2 else array.reshape(1, -1))
            trigger()
            # Copies laid out as CasADi's matrices were (column-major rows): the values are the same
            # either way, but reductions over them round in the order of their layout, and a run's
            # closed loop then differs by rounding from one evaluated through CasADi's own call.
            return tuple(out.T.copy(order="C").T for out in outputs)


def joint_cse(outputs: list) -> list:
    """Common subexpressions eliminated over all ``outputs`` (SX) at once, so that what two
    outputs share is computed once (``ca.cse`` per output would give each its own copy)."""
    sizes = [o.numel() for o in outputs]
    joined = ca.cse(ca.vertcat(*[ca.vec(o) for o in outputs]))
    parts = ca.vertsplit(joined, list(np.cumsum([0, *sizes])))
    return [ca.reshape(part, o.shape) for part, o in zip(parts, outputs)]


def shared_reciprocals(function: ca.Function) -> ca.Function:
    """``function`` (SX) with every division by a denominator that divides more than once
    replaced by a multiplication with that denominator's reciprocal, computed once: derivatives of
    a normalised field divide by the same one or two norms over and over (165 divisions by two
    denominators in the double integrator's model derivatives), and a division costs several
    multiplications. The result differs from ``function`` by rounding (an ulp per such division)."""
    counts: dict[int, int] = {}
    for k in range(function.n_instructions()):
        if function.instruction_id(k) == ca.OP_DIV:
            denominator = function.instruction_input(k)[1]
            counts[denominator] = counts.get(denominator, 0) + 1
    inputs = [ca.SX.sym(function.name_in(i), function.sparsity_in(i)) for i in range(function.n_in())]
    outputs = [ca.SX.zeros(function.sparsity_out(i)) for i in range(function.n_out())]
    work: dict[int, ca.SX] = {}
    reciprocal: dict[int, ca.SX] = {}  # work slot -> 1 / its current value (a slot is reused: reset on write)
    for k in range(function.n_instructions()):
        op, args, out = function.instruction_id(k), function.instruction_input(k), function.instruction_output(k)
        if op == ca.OP_INPUT:
            value = inputs[args[0]].nz[args[1]]
        elif op == ca.OP_OUTPUT:
            outputs[out[0]].nz[out[1]] = work[args[0]]
            continue
        elif op == ca.OP_CONST:
            value = ca.SX(function.instruction_constant(k))
        elif op == ca.OP_DIV and counts.get(args[1], 0) > 1:
            # CasADi folds x * (1/d) back into x / d; copysign(r, r) is r (also NaN and inf) and is
            # not folded
            if args[1] not in reciprocal:
                inverse = 1 / work[args[1]]
                reciprocal[args[1]] = ca.SX.binary(ca.OP_COPYSIGN, inverse, inverse)
            value = work[args[0]] * reciprocal[args[1]]
        elif len(args) == 1:
            value = ca.SX.unary(op, work[args[0]])
        else:
            value = ca.SX.binary(op, work[args[0]], work[args[1]])
        work[out[0]] = value
        reciprocal.pop(out[0], None)
    return ca.Function(function.name(), inputs, [ca.cse(o) for o in outputs],
                       function.name_in(), function.name_out())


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
    return max(1, min(2, usable_cores()))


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
        self.cores = usable_cores()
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


def usable_cores() -> int:
    """The CPUs this process may run on (its affinity), else the machine's."""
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


def compile_library(prefix: str, functions: list[ca.Function], sources: tuple[Path, ...] = (),
                    defines: dict | None = None) -> Path:
    """C for ``functions`` (CasADi code generation) plus ``sources``, compiled into one library
    (one translation unit; ``defines``: macros the sources see, e.g. a size fixed at compile time)."""
    try:
        texts = [Path(source).read_text(encoding="utf-8") for source in (*sources, KERNEL_HEADER)]
    except OSError as error:  # e.g. an install that left out a C source
        raise CompileError(f"cannot read the C source of {prefix}: {error}") from None
    generator = ca.CodeGenerator(f"{prefix}_model.c", {"with_header": False, "casadi_int": "long long int"})
    for function in functions:
        generator.add(function)
    model = "".join(f"#define {name} {value}\n" for name, value in sorted((defines or {}).items())) + generator.dump()
    compiler = require_compiler()
    host = () if os.environ.get("CURVETRACK_PORTABLE", "") not in ("", "0") else HOST_FLAGS
    key = [model, *texts, compiler, *FLAGS, "one unit", *host, _processor() if host else ""]
    digest = hashlib.sha256("\0".join(key).encode()).hexdigest()[:24]
    target = cache_dir() / f"{prefix}_{digest}.so"
    if target.exists():
        return target
    try:
        return _build(target, model, sources, compiler, prefix, host)
    except OSError as error:  # an unwritable cache, a full disk
        raise CompileError(f"cannot build {prefix} in {target.parent}: {error} (set CURVETRACK_CACHE)") from None


def _processor() -> str:
    """What identifies this processor's instruction set (a library built with -march=native runs
    on it): the model and the flags of /proc/cpuinfo's first processor, else the platform's."""
    import platform

    try:
        lines = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        lines = []
    wanted = ("model name", "flags", "features", "cpu part", "cpu implementer", "isa")
    found = {}
    for line in lines:
        name, _, value = line.partition(":")
        name = name.strip().lower()
        if name in wanted and name not in found:
            found[name] = value.strip()
    return f"{platform.machine()}|{platform.processor()}|" + "|".join(f"{k}={v}" for k, v in sorted(found.items()))


def _build(target: Path, model: str, sources: tuple[Path, ...], compiler: str, prefix: str,
           host: tuple[str, ...] = ()) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as work:
        model_file = Path(work) / f"{prefix}_model.c"
        model_file.write_text(model)
        # One translation unit: the driver's calls of the generated functions are direct (not
        # through the library's symbol table) and can be inlined.
        unit = Path(work) / f"{prefix}_unit.c"
        unit.write_text("".join(f'#include "{Path(s).resolve().as_posix()}"\n' for s in (model_file, *sources)))
        built = Path(work) / target.name
        command = [compiler, *FLAGS, f"-I{KERNEL_HEADER.parent}", str(unit), "-o", str(built), "-lm"]
        done = subprocess.run(command[:2] + list(host) + command[2:], capture_output=True, text=True)
        if done.returncode != 0 and host:  # a compiler without -march=native: the portable build
            done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["(no output)"])[0]
            raise CompileError(f"compiling {prefix} failed: {first}")
        os.replace(built, target)  # atomic: concurrent builders of one library agree
    return target
