"""The scenario and sweep files shipped with curvetrack, reachable by name from anywhere
(``curvetrack run dmpc-distributed-small``): they are package data under ``curvetrack/data/``
(in a checkout, ``scenarios/`` and ``sweeps/`` point there)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from curvetrack.params import ScenarioError

__all__ = ["shipped", "resolve", "data_directory"]

_FOLDERS = {"scenario": "scenarios", "sweep": "sweeps"}


def data_directory(what: str) -> Path:
    """The folder of the shipped files of ``what`` ("scenario" or "sweep")."""
    return Path(str(resources.files("curvetrack").joinpath("data", _FOLDERS[what])))


def shipped(what: str) -> list[str]:
    """The names of the shipped files of ``what``, sorted."""
    return sorted(path.stem for path in data_directory(what).glob("*.toml"))


def resolve(text: str | Path, what: str = "scenario") -> Path:
    """The file ``text`` names: a path as given when it exists or looks like one (a folder
    separator, a ``.toml`` ending: a missing one is the reader's to refuse), else the shipped
    file of that name; :class:`~curvetrack.params.ScenarioError` for a bare name that is
    neither."""
    path = Path(text)
    if path.exists() or path.suffix == ".toml" or len(path.parts) > 1:
        return path
    candidate = data_directory(what) / f"{text}.toml"
    if candidate.is_file():
        return candidate
    raise ScenarioError(f"{text}: no such file, nor a shipped {what} (shipped: {', '.join(shipped(what))})")
