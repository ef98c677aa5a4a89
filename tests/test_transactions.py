"""Nothing lost (issue 30): a run directory is written beside its target and moved into place
whole; a save that cannot complete leaves the target as it was, says so in one line (exit 1),
and keeps the finished data where it fits."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SMALL = str(ROOT / "scenarios" / "dmpc-distributed-small.toml")
QUAD = "scenarios/quad-8.toml"


def _run(out: Path, duration: float, *extra: str) -> list[str]:
    return ["run", SMALL, "--set", f"duration={duration}", "--out", str(out), "--quiet", *extra]


def _snapshot(directory: Path) -> dict:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def _duration(directory: Path) -> float:
    return json.loads((directory / "metrics.json").read_text())["duration"]


def _no_stage_left(parent: Path) -> None:
    assert not [p for p in parent.iterdir() if p.name.startswith(".curvetrack-")]


def test_a_rerun_replaces_the_previous_run_whole(tmp_path, run_main):
    out = tmp_path / "run"
    assert run_main(_run(out, 1.0))[0] == 0
    assert {"W.png", "report.html", "solves.npz"} <= set(os.listdir(out))
    assert run_main(_run(out, 2.0, "--no-plots", "--no-report"))[0] == 0
    assert sorted(os.listdir(out)) == ["metrics.json", "scenario.json", "solves.npz", "trajectory.npz"]  # no figure
    assert _duration(out) == 2.0
    _no_stage_left(tmp_path)


def test_a_figure_that_does_not_fit_leaves_the_previous_run_and_keeps_the_data_beside(tmp_path, run_main,
                                                                                        monkeypatch):
    import curvetrack.views.plots as plots

    out = tmp_path / "run"
    assert run_main(_run(out, 1.0))[0] == 0
    before = _snapshot(out)

    def full(fig, path, margins=None):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plots, "_save", full)
    code, _, err = run_main(_run(out, 2.0))
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "No space left on device" in lines[0] and "is as it was" in lines[0], err
    assert _snapshot(out) == before  # not one byte changed
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run.unsaved-")]
    assert len(kept) == 1 and str(kept[0]) in lines[0]
    assert _duration(kept[0]) == 2.0 and {"trajectory.npz", "scenario.json", "solves.npz"} <= set(os.listdir(kept[0]))
    _no_stage_left(tmp_path)
    monkeypatch.undo()
    code, out_text, err = run_main(["plot", str(kept[0])])  # the kept data is a run: its figures drawn anew
    assert code == 0, err


def test_data_that_does_not_fit_beside_goes_where_it_fits(tmp_path, run_main, monkeypatch):
    import curvetrack.experiments.result as result_module

    out, elsewhere = tmp_path / "disk" / "run", tmp_path / "elsewhere"
    real = result_module.write_npz_atomic

    def full_disk(path, **arrays):
        if Path(path).is_relative_to(tmp_path / "disk"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, **arrays)

    monkeypatch.setattr(result_module, "write_npz_atomic", full_disk)
    monkeypatch.setenv("CURVETRACK_UNSAVED", str(elsewhere))
    code, _, err = run_main(_run(out, 1.0))
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "was not created" in lines[0], err
    assert not out.exists()
    kept = list((elsewhere / "curvetrack-unsaved").iterdir())
    assert len(kept) == 1 and str(kept[0]) in lines[0] and _duration(kept[0]) == 1.0
    _no_stage_left(tmp_path / "disk")


def test_data_that_fits_nowhere_is_said_to_in_one_line(tmp_path, run_main, monkeypatch):
    import curvetrack.experiments.result as result_module

    def full_disk(path, **arrays):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(result_module, "write_npz_atomic", full_disk)
    code, _, err = run_main(_run(tmp_path / "run", 1.0))
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and "fits nowhere" in lines[0], err


def test_at_a_terminal_a_run_that_fits_nowhere_waits_for_another_place(tmp_path, run_main, monkeypatch):
    """Kept in memory while the user decides: here they name another directory."""
    import sys

    import curvetrack.experiments.result as result_module

    real = result_module.write_npz_atomic

    def full_disk(path, **arrays):
        if not Path(path).is_relative_to(tmp_path / "roomy"):
            raise OSError(errno.ENOSPC, "No space left on device")
        real(path, **arrays)

    monkeypatch.setattr(result_module, "write_npz_atomic", full_disk)
    monkeypatch.setattr(sys.stdin, "isatty", lambda: True, raising=False)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.setattr("builtins.input", lambda prompt="": str(tmp_path / "roomy" / "run"))
    code, _, err = run_main(_run(tmp_path / "full" / "run", 1.0))
    assert code == 0, err
    assert "fits nowhere" in err and _duration(tmp_path / "roomy" / "run") == 1.0


def test_a_directory_holding_other_files_is_refused_unless_forced(tmp_path, run_main):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    code, _, err = run_main(_run(out, 1.0))
    assert code == 2 and len(err.strip().splitlines()) == 1 and "notes.txt" in err and "--force" in err
    assert os.listdir(out) == ["notes.txt"]
    assert run_main(_run(out, 1.0, "--force"))[0] == 0
    assert (out / "notes.txt").read_text() == "my notes" and _duration(out) == 1.0  # kept beside the run
    assert run_main(_run(out, 2.0, "--force", "--no-plots"))[0] == 0
    assert (out / "notes.txt").read_text() == "my notes" and "W.png" not in os.listdir(out) and _duration(out) == 2.0


def test_the_working_directory_is_updated_in_place(tmp_path, run_main, monkeypatch):
    """--out . cannot be moved away from under the shell: its files are renamed into it."""
    assert run_main(_run(tmp_path, 1.0))[0] == 0
    monkeypatch.chdir(tmp_path)
    code, _, err = run_main(_run(Path("."), 2.0, "--no-plots"))
    assert code == 0, err
    assert _duration(tmp_path) == 2.0 and "W.png" not in os.listdir(tmp_path) and Path.cwd() == tmp_path


def _tmpfs(path: Path, size: str) -> bool:
    path.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(path)],
                          capture_output=True).returncode == 0


@pytest.mark.parametrize("free_kb", [70, 300, 1300])
def test_a_real_full_disk(tmp_path, free_kb):
    """The issue's case on a real small file system (root only: a tmpfs is mounted and unmounted
    here): a quadrotor run rerun into a directory holding a 5 s run, with little room left."""
    disk = tmp_path / "disk"
    if not _tmpfs(disk, "12m"):
        pytest.skip("mounting a tmpfs needs root")
    try:
        env = {**os.environ, "CURVETRACK_UNSAVED": str(tmp_path / "elsewhere")}
        command = [str(ROOT / ".venv" / "bin" / "curvetrack") if (ROOT / ".venv" / "bin" / "curvetrack").exists()
                   else "curvetrack", "run", str(ROOT / QUAD), "--out", str(disk / "run"), "-q"]
        first = subprocess.run([*command, "--set", "duration=5.0"], capture_output=True, text=True, env=env)
        assert first.returncode == 0, first.stderr
        before = _snapshot(disk / "run")
        available = shutil.disk_usage(disk).free
        (disk / "fill").write_bytes(b"\0" * max(0, available - free_kb * 1024))
        second = subprocess.run([*command, "--set", "duration=10.0"], capture_output=True, text=True, env=env)
        lines = second.stderr.strip().splitlines()
        assert second.returncode == 1 and len(lines) == 1 and "is as it was" in lines[0], second.stderr
        assert _snapshot(disk / "run") == before
        kept = Path(lines[0].split("saved in ")[1].split(" (")[0])
        assert _duration(kept) == 10.0
        _no_stage_left(disk)
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


def test_a_symbolic_link_to_a_run_directory_stays_a_link(tmp_path, run_main):
    real, link = tmp_path / "real", tmp_path / "link"
    assert run_main(_run(real, 1.0))[0] == 0
    link.symlink_to(real, target_is_directory=True)
    assert run_main(_run(link, 2.0, "--no-plots"))[0] == 0
    assert link.is_symlink() and _duration(real) == 2.0 and "W.png" not in os.listdir(real)
    _no_stage_left(tmp_path)
