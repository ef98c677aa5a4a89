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
           "remove_stale_temporaries", "prepare_output", "OutputError", "SaveError", "strict_json", "Stage",
           "foreign_entries", "unsaved_place"]

TEMP_PREFIX = ".curvetrack-"
STALE_AFTER_S = 10.0  # an older temporary file of ours belongs to a writer that died


def _file_mode() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


class OutputError(ValueError):
    """An output path that cannot be used; ``str(error)`` is one line naming it."""


class SaveError(RuntimeError):
    """A save that could not complete: ``str(error)`` is one line saying what was left as it was
    and where the finished data is (``kept``: that place, or None when it fits nowhere; then
    ``payload`` still holds it, for a caller that can ask the user what to do; ``target``: where
    it was to go)."""

    def __init__(self, message: str, kept: Path | None = None, payload: Any = None, target: Path | None = None):
        super().__init__(message)
        self.kept, self.payload, self.target = kept, payload, target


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


STALE_STAGE_AFTER_S = 3600.0  # a stage directory untouched this long belongs to a writer that died


def remove_stale_temporaries(directory: str | Path, older_than_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove our temporary files in ``directory`` left by a writer that was killed (those older
    than ``older_than_s``, so that a concurrent writer's file is left alone), and our stage
    directories (:class:`Stage`) untouched for an hour."""
    import shutil

    removed = []
    now = time.time()
    with contextlib.suppress(OSError):
        for entry in Path(directory).glob(f"{TEMP_PREFIX}*.tmp"):
            with contextlib.suppress(OSError):
                if entry.is_dir() and not entry.is_symlink():
                    if now - entry.stat().st_mtime > STALE_STAGE_AFTER_S:
                        shutil.rmtree(entry)
                        removed.append(entry)
                elif now - entry.stat().st_mtime > older_than_s:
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



def _directory_mode() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o777 & ~mask


def foreign_entries(directory: Path, known: tuple[str, ...]) -> list[str]:
    """The entries of an existing ``directory`` that are not among the ``known`` names (nor our
    temporary files): what replacing it whole would throw away."""
    try:
        names = sorted(entry.name for entry in Path(directory).iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return []
    return [name for name in names if name not in known and not name.startswith(TEMP_PREFIX)]


def _exchange(first: Path, second: Path) -> bool:
    """Swap two directories in one step (Linux renameat2 RENAME_EXCHANGE); False where the
    system cannot (then nothing happened)."""
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    at_cwd, exchange = -100, 2
    return renameat2(at_cwd, os.fsencode(first), at_cwd, os.fsencode(second), exchange) == 0


class Stage:
    """A directory's new contents, written into ``.curvetrack-<name>.<random>.tmp`` beside it
    and moved into place whole once complete (:meth:`commit`): until then the directory (a
    previous run, or nothing) is exactly as it was, whatever fails — a full disk, a figure, a
    Ctrl-C, a kill.

    The commit: a new directory is the stage renamed; an existing one is exchanged with the
    stage in one step (Linux's renameat2), and the previous contents removed. Where that
    cannot be done (another system; the working directory, a mount point or a symbolic link,
    which are not moved; or one holding files that are not ``known``, which are kept) each file
    is renamed into place, and the ``known`` files the new contents do not have are removed: a
    reader could see a mixture only during those renames."""

    def __init__(self, target: str | Path, known: tuple[str, ...] = ()):
        self.target = Path(os.path.abspath(target))  # "." has no name, and its parent is itself
        self.known = known
        self.path = self.target.parent / f"{TEMP_PREFIX}{self.target.name}.{secrets.token_hex(4)}.tmp"
        self.committed = False

    def __enter__(self) -> "Stage":
        return self.open()

    def open(self) -> "Stage":
        """Create the stage directory (the target's mode, or the usual one for a new directory)."""
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self.path.mkdir()
        mode = self.target.stat().st_mode & 0o7777 if self.target.is_dir() else _directory_mode()
        os.chmod(self.path, mode)
        return self

    def commit(self) -> None:
        import shutil

        target = self.target
        if not target.exists():
            os.rename(self.path, target)
        elif self._movable() and not foreign_entries(target, self.known) and _exchange(self.path, target):
            shutil.rmtree(self.path, ignore_errors=True)  # the previous contents, now at the stage's name
        else:
            names = {entry.name for entry in self.path.iterdir()}
            for name in sorted(names):
                os.replace(self.path / name, target / name)
            for name in self.known:
                if name not in names and (target / name).is_file():
                    (target / name).unlink()
            shutil.rmtree(self.path, ignore_errors=True)
        self.committed = True

    def _movable(self) -> bool:
        """Can the target directory itself be swapped? Not the working directory (the shell
        would be left in the removed one), a mount point, or a symbolic link (the link would
        be replaced, not the directory it names)."""
        if self.target.is_symlink():
            return False
        target = self.target.resolve()
        return target != Path.cwd().resolve() and not os.path.ismount(target)

    def keep(self, name: str) -> Path:
        """The stage renamed to ``name`` beside the target (what a save that could not complete
        keeps in sight, e.g. ``run.unsaved-20261218-013000``)."""
        kept = self.target.parent / name
        os.rename(self.path, kept)
        self.committed = True  # nothing left to remove
        return kept

    def discard(self) -> None:
        import shutil

        shutil.rmtree(self.path, ignore_errors=True)

    def close(self) -> None:
        """Remove the stage unless it was committed or kept."""
        if not self.committed:
            self.discard()

    def __exit__(self, *exc) -> bool:
        self.close()
        return False


def unsaved_place(name: str) -> list[Path]:
    """Where a save that did not fit beside its target may go instead, in turn: the temporary
    directory, then the user's cache (``$CURVETRACK_UNSAVED`` first, if set)."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    places = [os.environ.get("CURVETRACK_UNSAVED"), tempfile.gettempdir(),
              os.path.join(os.path.expanduser("~"), ".cache", "curvetrack")]
    seen, out = set(), []
    for place in places:
        if place and place not in seen:
            seen.add(place)
            out.append(Path(place) / "curvetrack-unsaved" / f"{name}-{stamp}-{secrets.token_hex(2)}")
    return out
