"""The project as users install it: a wheel (not the editable checkout) with every C source the
compiled kernels are built from, installed into a fresh virtual environment and run from there."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(command, **options):
    done = subprocess.run(command, capture_output=True, text=True, timeout=600, **options)
    assert done.returncode == 0, f"{command}: {done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    return done


def test_a_wheel_installed_in_a_fresh_venv_runs_the_compiled_kernels(tmp_path):
    source = tmp_path / "source"  # a copy, so that the build leaves the checkout as it was
    source.mkdir()
    for name in ("pyproject.toml", "PYPI.md", "LICENSE"):
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(ROOT / "src", source / "src", ignore=shutil.ignore_patterns("*.egg-info", "__pycache__"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path / "dist"),
          str(source)])
    (wheel,) = (tmp_path / "dist").glob("curvetrack-*.whl")
    packed = set(zipfile.ZipFile(wheel).namelist())
    sources = {str(p.relative_to(ROOT / "src")) for p in (ROOT / "src" / "curvetrack").rglob("*.[ch]")}
    data = {str(p.relative_to(ROOT / "src")) for p in (ROOT / "src" / "curvetrack" / "data").rglob("*.toml")}
    assert sources and data and sources | data <= packed, (sources | data) - packed
    assert {"curvetrack/views/player.js", "curvetrack/views/report.css"} <= packed
    assert any(name.endswith(".dist-info/licenses/LICENSE") for name in packed)

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)])
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "-q", str(wheel)])
    # The dependencies come from this environment (a plain path: its editable checkout is not seen).
    site = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    Path(site, "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    env = {**os.environ, "CURVETRACK_CACHE": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}  # compile afresh
    env.pop("PYTHONPATH", None)
    where = _run([str(python), "-c", "import curvetrack; print(curvetrack.__file__)"], cwd=tmp_path, env=env)
    assert where.stdout.strip().startswith(str(venv)), where.stdout
    curvetrack = str(venv / "bin" / "curvetrack")
    # the shipped scenarios by name, outside the checkout
    quad = _run([curvetrack, "run", "quad-4", "--set", "duration=1.0", "--no-plots", "--out", str(tmp_path / "quad")],
                cwd=tmp_path, env=env)
    assert "RuntimeWarning" not in quad.stderr, quad.stderr
    metrics = json.loads((tmp_path / "quad" / "metrics.json").read_text())
    assert metrics["engine"] == "compiled" and metrics["duration"] == 1.0 and metrics["collisions"] == 0
    _run([curvetrack, "run", "dmpc-distributed-small", "--set", "duration=1.0", "--set", 'mpc.solver="fast"',
          "--no-plots", "--out", str(tmp_path / "dmpc")], cwd=tmp_path, env=env)
    metrics = json.loads((tmp_path / "dmpc" / "metrics.json").read_text())
    assert metrics["solver"] == "fast" and metrics["solves"] > 0 and metrics["solver_failures"] == 0
    # every kernel built from the installed sources: the engine, the field, the contact check, the solver
    built = {path.name.split("_")[0] for path in (tmp_path / "cache").glob("*.so")}
    assert {"cascade", "field", "contacts", "ct"} <= built, built
    listed = _run([curvetrack, "list"], cwd=tmp_path, env=env).stdout
    assert "fig5-12" in listed and str(venv) in listed  # the sweeps too, from the installed package


def test_the_long_description_has_no_link_that_only_works_in_the_checkout():
    import re

    text = (ROOT / "PYPI.md").read_text()
    relative = [target for target in re.findall(r"\]\(([^)]+)\)", text) if not target.startswith(("http", "#"))]
    assert relative == [] and "<img" not in text
