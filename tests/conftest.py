import os

os.environ.setdefault("MPLBACKEND", "Agg")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def root() -> Path:
    return ROOT


@pytest.fixture
def run_main(capsys):
    """Run the console entry point in this process: ``run_main(argv) -> (exit status, stdout, stderr)``."""
    from curvetrack.cli import main

    def run(argv: list[str]) -> tuple[int, str, str]:
        capsys.readouterr()
        with pytest.raises(SystemExit) as stopped:
            main(argv)
        captured = capsys.readouterr()
        return stopped.value.code, captured.out, captured.err

    return run


@pytest.fixture
def refused_in_one_line(run_main):
    """``refused_in_one_line(argv, key, out)``: the command exits 2 with one line
    ``curvetrack: error: ...`` that names ``key``, and ``out`` was not created."""

    def check(argv: list[str], key: str, out: Path) -> None:
        code, _, err = run_main(argv)
        lines = err.strip().splitlines()
        assert code == 2
        assert len(lines) == 1 and lines[0].startswith("curvetrack: error: ") and key in lines[0], lines
        assert not out.exists()

    return check


@pytest.fixture
def loaded_by():
    """``loaded_by(setup, call, module) -> (before, after)``: whether ``module`` is imported in a
    fresh interpreter (at the repository's root) after the statements ``setup`` and after ``call``
    too: what a set-up loads before a loop's first step."""
    import subprocess
    import sys

    def check(setup: str, call: str, module: str) -> tuple[bool, bool]:
        script = f"import sys\n{setup}\nbefore = {module!r} in sys.modules\n{call}\nprint(before, {module!r} in sys.modules)\n"
        done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert done.returncode == 0, done.stderr[-2000:]
        before, after = done.stdout.split()
        return before == "True", after == "True"

    return check
