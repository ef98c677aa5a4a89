"""The README's Python examples run as written (in a scratch directory)."""

import contextlib
import io
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def python_blocks():
    return re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_readme_examples_run(tmp_path, monkeypatch):
    blocks = python_blocks()
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    (tmp_path / "scenarios").symlink_to(ROOT / "scenarios")
    outputs = []
    for block in blocks:
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            exec(compile(block, "README.md", "exec"), {})  # our own documentation, not user input
        outputs.append(buffer.getvalue())
    assert float(outputs[0].strip()) < 1e-3  # the steered robots are on the curve
    assert (tmp_path / "runs" / "mine" / "metrics.json").exists()
    assert (tmp_path / "runs" / "mine" / "trajectories.png").exists()
    # the user's own loop steered by DmpcController: on its way to the curve, without contact
    (loop,) = [out for out in outputs if "closest pair" in out]
    closest = float(re.search(r"closest pair ([0-9.]+) m", loop).group(1))
    assert closest > 0.6 and "400 cycles" in loop
