"""The documentation's Python examples run as written (in a scratch directory): the README's and
the tutorial's; and the refusals the command-line reference shows are what the command line says."""

import contextlib
import io
import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.S)


def _run_blocks(blocks: list[str]) -> list[str]:
    outputs = []
    for block in blocks:
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            exec(compile(block, "docs", "exec"), {})  # our own documentation, not user input
        outputs.append(buffer.getvalue())
    return outputs


def test_readme_examples_run(tmp_path, monkeypatch):
    blocks = python_blocks(ROOT / "README.md")
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    outputs = _run_blocks(blocks)
    assert float(outputs[0].strip()) < 1e-3  # the steered robots are on the curve
    assert (tmp_path / "runs" / "mine" / "metrics.json").exists()
    assert (tmp_path / "runs" / "mine" / "trajectories.png").exists()
    assert len(eval(outputs[1].strip().splitlines()[-1])) == 6  # a mean theta_2 per robot


def test_the_python_tutorial_runs(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    outputs = _run_blocks(python_blocks(ROOT / "docs" / "tutorials" / "python.md"))
    # the user's own loop steered by DmpcController: on its way to the curve, without contact
    (loop,) = [out for out in outputs if "closest pair" in out]
    closest = float(re.search(r"closest pair ([0-9.]+) m", loop).group(1))
    assert closest > 0.6 and "400 cycles" in loop


def test_the_refusals_the_reference_shows_are_the_command_lines(run_main, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    text = (ROOT / "docs" / "reference" / "command-line.md").read_text()
    shown = re.findall(r"^\$ curvetrack (.*)\n(curvetrack: error: .*)$", text, flags=re.M)
    assert len(shown) >= 4
    for command, line in shown:
        code, _, err = run_main(shlex.split(command))
        assert code == 2 and err.strip() == line, (command, err)
