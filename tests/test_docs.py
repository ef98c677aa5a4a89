"""The documentation site builds offline with --strict (no broken link, no missing page, no
warning), every page is reachable from its navigation, and every results table a page includes
was written by a benchmark script."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _nav_pages() -> set[str]:
    text = (ROOT / "mkdocs.yml").read_text()
    nav = text[text.index("\nnav:"):]
    return set(re.findall(r":\s*([\w/\-.]+\.md)\s*$", nav, flags=re.M))


def test_every_page_is_in_the_navigation():
    pages = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*.md") if not p.relative_to(DOCS).parts[0].startswith("_")}
    assert pages == _nav_pages(), (pages ^ _nav_pages())


def test_every_included_table_was_written_by_a_script():
    included = set()
    for page in DOCS.rglob("*.md"):
        included |= set(re.findall(r'^--8<-- "([^"]+)"$', page.read_text(), flags=re.M))
    for name in included:
        text = (DOCS / "_generated" / name).read_text()
        assert text.startswith("<!-- written by `python benchmarks/"), name


@pytest.mark.timeout(600)
def test_the_site_builds_with_strict(tmp_path):
    pytest.importorskip("mkdocs")
    # not --quiet: it drops the warnings before --strict counts them
    done = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
                          cwd=ROOT, capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert done.returncode == 0 and "WARNING" not in done.stderr, done.stderr[-3000:]
    for page in _nav_pages():
        stem = page[: -len("index.md")] if page.endswith("index.md") else page[:-3] + "/"
        built = tmp_path / "site" / stem / "index.html"
        assert built.is_file(), page
    api = (tmp_path / "site" / "reference" / "api" / "dmpc" / "index.html").read_text()
    assert "ThetaStrategy" in api and "DmpcController" in api  # the API reference is generated from the docstrings
    cli = (tmp_path / "site" / "reference" / "command-line" / "index.html").read_text()
    assert "curvetrack sweep" in cli and "--scheduler" in cli  # the help of every command, from the code
