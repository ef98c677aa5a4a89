"""Generated C, compiled once and cached: CasADi functions (+ hand-written C) -> a shared library.

Used by the fast OCP backend (:mod:`curvetrack.mpc.fast`) and the compiled quadrotor plant
(:mod:`curvetrack.dynamics.quadrotor_fast`). Libraries are keyed by the SHA-256 of everything
that goes into them (sources, compiler, flags), so a changed model or driver rebuilds and an
unchanged one loads in microseconds; concurrent builders agree through an atomic rename.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["CompileError", "cache_dir", "compile_library", "default_threads", "require_compiler"]

FLAGS = ("-O2", "-shared", "-fPIC", "-std=c99", "-fopenmp")


class CompileError(RuntimeError):
    """The C compiler is missing or failed."""


def cache_dir() -> Path:
    """Where compiled libraries live: $CURVETRACK_CACHE, else ~/.cache/curvetrack/kernels."""
    root = os.environ.get("CURVETRACK_CACHE")
    return Path(root) if root else Path.home() / ".cache" / "curvetrack" / "kernels"


def default_threads() -> int:
    """OpenMP threads for the compiled kernels: $CURVETRACK_THREADS, else min(2, cores)."""
    value = os.environ.get("CURVETRACK_THREADS")
    if value is not None and value.strip().isdigit() and int(value) > 0:
        return int(value)
    return max(1, min(2, os.cpu_count() or 1))


def require_compiler() -> str:
    """The C compiler to use ($CC, cc or gcc); :class:`CompileError` if there is none."""
    for candidate in (os.environ.get("CC"), "cc", "gcc"):
        if candidate and shutil.which(candidate):
            return candidate
    raise CompileError("compiled kernels need a C compiler: install gcc or set CC")


_compiler = require_compiler


def compile_library(prefix: str, functions: list[ca.Function], sources: tuple[Path, ...] = ()) -> Path:
    """C for ``functions`` (CasADi code generation) plus ``sources``, compiled into one library."""
    generator = ca.CodeGenerator(f"{prefix}_model.c", {"with_header": False, "casadi_int": "long long int"})
    for function in functions:
        generator.add(function)
    model = generator.dump()
    texts = [Path(source).read_text() for source in sources]
    compiler = _compiler()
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
        command = [compiler, *FLAGS, str(source), *map(str, sources), "-o", str(built), "-lm"]
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode != 0:
            first = (done.stderr.strip().splitlines() or ["(no output)"])[0]
            raise CompileError(f"compiling {prefix} failed: {first}")
        os.replace(built, target)  # atomic: concurrent builders of one library agree
    return target
