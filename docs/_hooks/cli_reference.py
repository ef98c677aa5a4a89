"""A MkDocs hook: ``<!-- curvetrack --help -->`` in a page becomes the help of every command of the
command line, as ``curvetrack COMMAND --help`` prints it (so the reference cannot drift from the
code)."""

from __future__ import annotations

import os

MARKER = "<!-- curvetrack --help -->"


def _help(argv: list[str]) -> str:
    from typer.testing import CliRunner

    from curvetrack.cli import app

    result = CliRunner().invoke(app, [*argv, "--help"], env={"COLUMNS": "110", "NO_COLOR": "1", "TERM": "dumb"},
                                prog_name="curvetrack")
    return result.output.rstrip()


def _commands() -> list[list[str]]:
    import typer

    from curvetrack.cli import app

    group = typer.main.get_command(app)
    out = []
    for name, command in group.commands.items():
        subcommands = getattr(command, "commands", None)
        if subcommands:
            out += [[name, sub] for sub in subcommands]
        else:
            out.append([name])
    return out


def on_page_markdown(markdown: str, page, config, files) -> str:
    if MARKER not in markdown:
        return markdown
    os.environ.setdefault("MPLBACKEND", "Agg")
    parts = [f"```text\n{_help([])}\n```"]
    for argv in _commands():
        parts.append(f"## curvetrack {' '.join(argv)}\n\n```text\n{_help(argv)}\n```")
    return markdown.replace(MARKER, "\n\n".join(parts))
