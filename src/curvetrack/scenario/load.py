"""Load scenario files: TOML text -> dotted ``--set`` overrides -> validated settings.

Every problem with user input becomes a :class:`ScenarioError` whose message is one line,
``<dotted.key>: <rule>``; the CLI prints it and exits with status 2.
"""

from __future__ import annotations

import copy
import re
import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping

from pydantic import BaseModel, ValidationError

from curvetrack.params import ScenarioError

__all__ = ["ScenarioError", "DOTTED_KEY", "read_toml", "apply_overrides", "set_values", "parse_override", "parse_value",
           "validate", "load_scenario"]


def _kinds() -> dict[str, type[BaseModel]]:
    from curvetrack.scenario.settings import SCENARIOS

    return SCENARIOS


def read_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise ScenarioError(f"{path}: cannot read ({error.__class__.__name__})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: not valid TOML ({error})") from None


_BARE_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")
DOTTED_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def parse_value(text: str) -> Any:
    """A TOML value as ``--set`` reads it: a bare word such as ``set`` is the string "set"
    (``true``/``false`` stay booleans); ValueError for anything else."""
    text = text.strip()
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError:
        if _BARE_WORD.match(text):
            return text
        raise ValueError(f"{text!r} is not a TOML value (quote strings: '\"...\"')") from None


def parse_override(item: str) -> tuple[str, Any]:
    """``"robots.count=6"`` -> ("robots.count", 6). VALUE is a TOML value; a bare word such as
    ``set`` is taken as the string "set" for convenience (``true``/``false`` stay booleans)."""
    if "=" not in item:
        raise ScenarioError(f"--set {item}: expected KEY=VALUE")
    key, _, text = item.partition("=")
    key, text = key.strip(), text.strip()
    if not DOTTED_KEY.match(key):
        raise ScenarioError(f"--set {key}: not a dotted key")
    try:
        return key, parse_value(text)
    except ValueError as error:
        raise ScenarioError(f"--set {key}: {error}") from None


def set_values(data: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``data`` with each dotted ``key: value`` set (values as they are: tables,
    arrays of tables, scalars)."""
    result = copy.deepcopy(dict(data))
    for key, value in values.items():
        parts = key.split(".")
        node = result
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ScenarioError(f"{'.'.join(parts[: depth + 1])}: is a value, not a table")
            node = child
        node[parts[-1]] = copy.deepcopy(value)
    return result


def apply_overrides(data: Mapping[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """A copy of ``data`` with each ``KEY=VALUE`` (TOML value) applied at its dotted path."""
    result = dict(data)
    for item in overrides:
        key, value = parse_override(item)
        result = set_values(result, {key: value})
    return result


def _format(error: ValidationError) -> str:
    first = error.errors()[0]
    loc = [str(part) for part in first["loc"] if not isinstance(part, int)]
    indices = [part for part in first["loc"] if isinstance(part, int)]
    message = first["msg"]
    for prefix in ("Value error, ", "Assertion failed, "):
        if message.startswith(prefix):
            message = message[len(prefix) :]
    # Validators spanning several fields start their message with the field they blame.
    # (dotted from a scenario-level validator: "mpc.zeta: ..."; the expression parser's own
    # "refused: ..." names no field)
    match = re.match(r"^([A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*): (.*)$", message)
    if match and match.group(1) != "refused":
        loc.extend(match.group(1).split("."))
        message = match.group(2)
    if first["type"] == "extra_forbidden":
        message = "unknown key"
    elif first["type"] == "missing":
        message = "required key is missing"
    elif first["type"].startswith("literal_error"):
        message = f"unknown value {first.get('input')!r}; {message[0].lower()}{message[1:]}"
    else:
        message = message[0].lower() + message[1:]
        given = first.get("input")
        if isinstance(given, (int, float, str, bool)) and first["type"] not in ("value_error", "assertion_error"):
            shown = repr(given) if not isinstance(given, str) or len(given) <= 60 else \
                f"{given[:40]!r}... ({len(given)} characters)"
            message += f" (got {shown})"
    key = ".".join(loc) or "scenario"
    where = f" (item {indices[0]})" if indices and first["type"] != "extra_forbidden" else ""
    return f"{key}{where}: {message}"


def validate(data: Mapping[str, Any]) -> BaseModel:
    """Validate a scenario table by its ``kind``; raises :class:`ScenarioError`."""
    kind = data.get("kind", "dmpc")
    kinds = _kinds()
    if not isinstance(kind, str) or kind not in kinds:
        raise ScenarioError(f"kind: unknown value {kind!r}; expected one of {', '.join(sorted(kinds))}")
    try:
        return kinds[kind].model_validate(dict(data))
    except ValidationError as error:
        raise ScenarioError(_format(error)) from None


def load_scenario(path: str | Path, overrides: Iterable[str] = ()) -> BaseModel:
    """Read, override and validate a scenario file (or a shipped scenario, by name:
    :func:`~curvetrack.scenario.library.resolve`)."""
    from curvetrack.scenario.library import resolve

    return validate(apply_overrides(read_toml(resolve(path, "scenario")), overrides))
