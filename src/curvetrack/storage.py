"""Files that are never half-written, output directories checked before any work is done.

Every file curvetrack writes (JSON, npz, CSV, PNG) goes to a temporary file beside its target,
named ``.curvetrack-<name>.<random>.tmp``, which is renamed onto the target once complete: a
reader sees the old file or the new one, never a part. A process killed mid-write (SIGKILL,
power loss) leaves only such a temporary file; the next run or ``plot`` in that directory
removes it (:func:`remove_stale_temporaries`). Files get the usual ``0666 & ~umask`` mode,
like any file the user's shell would create.

:func:`prepare_output` checks an output directory before a run starts (an empty path, a
file, a path under a file, a directory that cannot be written: refused with one line), with
or without creating it.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import secrets
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

__all__ = ["TEMP_PREFIX", "atomic_path", "write_json_atomic", "write_npz_atomic", "write_csv_atomic",
           "remove_stale_temporaries", "prepare_output", "OutputError", "strict_json"]

TEMP_PREFIX = ".curvetrack-"
STALE_AFTER_S = 10.0  # an older temporary file of ours belongs to a writer that died


def _file_mode() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


class OutputError(ValueError):
    """An output path that cannot be used; ``str(error)`` is one line naming it."""


def strict_json(value: Any) -> Any:
    """Non-finite floats become null: strict JSON has no NaN or Infinity."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: strict_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(item) for item in value]
    return value


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block ends
    without an exception, removed otherwise."""
    path = Path(path)
    temporary = path.parent / f"{TEMP_PREFIX}{path.name}.{secrets.token_hex(4)}.tmp"
    try:
        yield temporary
        os.chmod(temporary, _file_mode())
        os.replace(temporary, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            temporary.unlink()


def write_json_atomic(path: str | Path, data: Any) -> None:
    """Strict JSON (non-finite numbers as null), atomically."""
    with atomic_path(path) as temporary:
        with open(temporary, "w", encoding="utf-8") as handle:
            json.dump(strict_json(data), handle, indent=2, allow_nan=False)
            handle.write("\n")


def write_npz_atomic(path: str | Path, **arrays: np.ndarray) -> None:
    """An npz (``np.load`` reads it), atomically. Not compressed: a run's float trajectories
    compress by about a fifth (quad-8, 80 s: 9.9 MB to 8.0 MB), and compressing them takes more
    than half as long as that run's loop (``benchmarks/outputs.py``)."""
    with atomic_path(path) as temporary:
        with open(temporary, "wb") as handle:
            np.savez(handle, **arrays)


def write_csv_atomic(path: str | Path, rows: list[dict]) -> None:
    """A CSV with the union of the rows' keys as header (in first-seen order), atomically."""
    fields = list(dict.fromkeys(key for row in rows for key in row))
    with atomic_path(path) as temporary:
        with open(temporary, "w", newline="", encoding="utf-8") as handle:
            writer = csv.DictWriter(handle, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)


def remove_stale_temporaries(directory: str | Path, older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove our temporary files in ``directory`` left by a writer that was killed (those older
    than ``older_than_s``, so that a concurrent writer's file is left alone)."""
    removed = []
    now = time.time()
    with contextlib.suppress(OSError):
        for entry in Path(directory).glob(f"{TEMP_PREFIX}*.tmp"):
            with contextlib.suppress(OSError):
                if now - entry.stat().st_mtime > older_than_s:
                    entry.unlink()
                    removed.append(entry)
    return removed


def prepare_output(text: str | Path, key: str = "--out", create: bool = True) -> Path:
    """Check an output directory before any work (and create it unless ``create`` is False: a
    run's :meth:`RunResult.save` creates it when there is something to save, so a refusal, or
    a run stopped before its first step, leaves nothing behind). :class:`OutputError` for an empty path, an existing non-directory, a path under a file, or
    a place where a file (or the directory) cannot be created."""
    if str(text).strip() == "":
        raise OutputError(f"{key}: empty path (give a directory, e.g. runs/mine)")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{key} {path}: exists and is not a directory")
    missing = next((p for p in [*reversed(path.parents), path] if not p.exists()), None)
    existing = path if missing is None else missing.parent
    if not existing.is_dir():
        raise OutputError(f"{key} {path}: {existing} is not a directory")
    try:  # a probe of what the run will do there: create a directory, or a file and rename it
        if missing is None:
            probe = existing / f"{TEMP_PREFIX}probe.{secrets.token_hex(4)}.tmp"
            probe.write_bytes(b"curvetrack")
            os.replace(probe, probe.with_suffix(".tmp2"))
            probe.with_suffix(".tmp2").unlink()
        else:
            os.rmdir(tempfile.mkdtemp(prefix=TEMP_PREFIX, suffix=".tmp", dir=existing))
    except OSError as error:
        for leftover in existing.glob(f"{TEMP_PREFIX}probe.*"):
            with contextlib.suppress(OSError):
                leftover.unlink()
        raise OutputError(f"{key} {path}: cannot write there ({error.strerror or error})") from None
    if create and missing is not None:
        try:
            path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise OutputError(f"{key} {path}: cannot create the directory ({error.strerror or error})") from None
    return path

