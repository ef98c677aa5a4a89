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
