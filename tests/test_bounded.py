"""Bounded outputs (issue 30): animations and reports estimate their size before they start; an
animation past its limit is refused in one line, a report decimates its player to fit."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from test_report import open_page

SMALL = "scenarios/dmpc-distributed-small.toml"


@pytest.fixture(scope="module")
def run40(tmp_path_factory) -> Path:
    from curvetrack.cli import main

    out = tmp_path_factory.mktemp("bounded") / "run"
    with pytest.raises(SystemExit) as stopped:
        main(["run", SMALL, "--set", 'mpc.mode="none"', "--out", str(out), "--quiet"])  # 40 s, 401 samples
    assert stopped.value.code == 0
    return out


@pytest.mark.parametrize("options, words", [
    (["--fps", "1e6"], "4e+07 frames"),
    (["--speed", "1e-9"], "8e+11 frames"),
    (["--fps", "inf"], "--fps"),
    (["--fps", "20", "--max-frames", "799"], "800 frames"),
])
def test_an_animation_past_its_limit_is_refused_before_drawing(run40, run_main, options, words):
    before = sorted(p.name for p in run40.iterdir())
    code, _, err = run_main(["animate", str(run40), *options])
    assert code == 2 and len(err.strip().splitlines()) == 1 and words in err, err
    assert sorted(p.name for p in run40.iterdir()) == before  # nothing written, no temporary file


def test_a_gif_too_large_for_memory_is_refused(run40):
    from curvetrack.views.animate import AnimationError, check_options

    check_options(run40 / "a.gif", 20.0, 1.0, 40.0, max_memory=1e9)  # 800 frames: 0.39 GB
    with pytest.raises(AnimationError, match=r"holds about 0\.361 GB in memory, over the limit of 0\.0931 GB"):
        check_options(run40 / "a.gif", 20.0, 1.0, 40.0, max_memory=1e8)
    check_options(run40 / "a.mp4", 20.0, 1.0, 40.0, max_memory=1e8)  # an MP4 streams its frames


def test_a_report_decimates_to_fit_its_size_and_still_plays(run40, tmp_path, run_main):
    full = tmp_path / "full.html"
    assert run_main(["report", str(run40), "--out", str(full)])[0] == 0
    limit = int((full.stat().st_size + (run40 / "W.png").stat().st_size) / 2)  # between the figures and the whole
    fitted = tmp_path / "fitted.html"
    code, out, err = run_main(["report", str(run40), "--out", str(fitted), "--max-size", str(limit)])
    assert code == 0, err
    assert fitted.stat().st_size <= limit < full.stat().st_size
    text = " ".join(fitted.read_text(encoding="utf-8").split())
    shown = re.search(r"(\d+) frames: every (\d+)th of 401 samples, and the last \(to keep the page within", text)
    assert shown, text[:2000]
    frames, stride = int(shown.group(1)), int(shown.group(2))
    assert frames == len(range(0, 401, stride)) + (0 if 400 % stride == 0 else 1) and 2 <= frames < 401
    dom, state, errors, console = open_page(fitted, f"#frame={frames - 1}")
    assert errors.strip() == "" and console == [], (errors, console)
    assert state["frame"] == frames - 1 and state["t"] == pytest.approx(40.0)  # the last sample is always kept


def test_a_report_that_cannot_fit_two_frames_is_refused(run40, tmp_path, run_main):
    code, _, err = run_main(["report", str(run40), "--out", str(tmp_path / "r.html"), "--max-size", "20K"])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--max-size" in err and "frames, over the limit" in err
    assert not (tmp_path / "r.html").exists()
    code, _, err = run_main(["report", str(run40), "--max-size", "lots"])
    assert code == 2 and "--max-size" in err
