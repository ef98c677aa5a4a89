"""The layout follows the block diagram: each part of the package imports only the parts before it
(docs/explanation/design.md), at the top of a module or inside a function alike."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "curvetrack"
ORDER = ["params", "codegen", "storage", "starts", "curves", "obstacles", "safety", "fields", "views", "dynamics", "controllers",
         "mpc", "admm", "dmpc", "sim", "scenario", "experiments", "studies", "swarm", "console", "cli", "__init__"]


def _part(path: Path) -> str:
    first = path.relative_to(PACKAGE).parts[0]
    return first[:-3] if first.endswith(".py") else first


def _absolute(path: Path, node: ast.ImportFrom) -> str:
    """The dotted module an ``ImportFrom`` names, relative imports resolved against ``path``."""
    if node.level == 0:
        return node.module or ""
    package = ["curvetrack", *path.relative_to(PACKAGE).parent.parts]
    base = package[: len(package) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        module = _absolute(path, node) if isinstance(node, ast.ImportFrom) else ""
        if module.startswith("curvetrack."):
            names.add(module.split(".")[1])
        elif isinstance(node, ast.Import):
            names |= {alias.name.split(".")[1] for alias in node.names if alias.name.startswith("curvetrack.")}
    return names


def test_every_part_is_in_the_order():
    parts = {_part(path) for path in PACKAGE.rglob("*.py")}
    assert parts <= set(ORDER), parts - set(ORDER)


def test_no_import_runs_back_up():
    rank = {part: k for k, part in enumerate(ORDER)}
    upward = []
    for path in PACKAGE.rglob("*.py"):
        mine = _part(path)
        for other in _imports(path) - {mine}:
            if rank[other] > rank[mine]:
                upward.append(f"{path.relative_to(PACKAGE)} imports curvetrack.{other}")
    assert upward == []
