"""The HTML reports (curvetrack.views.html), opened in a real browser: headless Chromium loads each
page, runs its player and prints the DOM; the page's state (the frame shown and the positions it
drew) and any script error are read back from it."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import textwrap
from html import unescape
from pathlib import Path

import numpy as np
import pytest

CHROMIUM = next((found for name in ("chromium", "chromium-browser", "google-chrome") if (found := shutil.which(name))),
                None)
SMALL = "scenarios/dmpc-distributed-small.toml"


def need_browser() -> str:
    if CHROMIUM is None:
        if os.environ.get("CURVETRACK_BROWSER_REQUIRED"):  # .ci/run: the browser tests never skip in CI
            pytest.fail("headless Chromium is required here but not installed (apt-get install chromium)")
        pytest.skip("headless Chromium is not installed: apt-get install chromium (Debian) runs the browser tests")
    return CHROMIUM


def open_page(path: Path, fragment: str = "") -> tuple[str, dict, str, list[str]]:
    """(DOM, the player's state or {}, the page's script errors, console errors) of ``path``."""
    done = subprocess.run(
        [need_browser(), "--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions",
         "--enable-logging=stderr", "--v=0", "--virtual-time-budget=5000", "--dump-dom",
         Path(path).resolve().as_uri() + fragment],
        capture_output=True, text=True, timeout=120)
    dom = done.stdout
    state = re.search(r'<pre id="ct-state"[^>]*>(.*?)</pre>', dom, re.S)
    errors = re.search(r'<pre id="ct-errors"[^>]*>(.*?)</pre>', dom, re.S)
    console = [line for line in done.stderr.splitlines() if ":CONSOLE" in line]  # the reports log nothing
    return dom, json.loads(unescape(state.group(1))) if state else {}, unescape(errors.group(1)) if errors else "", console


def frames_of(samples: int) -> np.ndarray:
    from curvetrack.views.html import _frames

    return _frames(samples)


def check_player(run: Path, dim: int) -> None:
    trajectory = np.load(run / "trajectory.npz")
    position, t = trajectory["position"], trajectory["t"]
    frames = frames_of(len(t))
    assert (run / "report.html").stat().st_size < 5e6
    shown = {}
    for k in (0, len(frames) // 2, len(frames) - 1):  # moving the slider to frame k
        dom, state, errors, console = open_page(run / "report.html", f"#frame={k}")
        assert errors.strip() == "" and console == [], (errors, console)
        assert state["frame"] == k and state["robots"] == position.shape[1] and state["drawn"] == position.shape[1]
        assert state["t"] == pytest.approx(t[frames[k]], abs=1e-4)
        assert np.allclose(np.array(state["position"], dtype=float), position[frames[k]], atol=6e-4)
        assert len(state["position"][0]) == dim
        assert state["firstFrameMs"] is not None
        shown[k] = np.array(state["position"], dtype=float)
    assert not np.allclose(shown[0], shown[len(frames) - 1])  # the robots moved with the slider


def test_a_dmpc_runs_report_plays_it_in_a_browser(tmp_path, run_main):
    need_browser()
    out = tmp_path / "run"
    code, _, err = run_main(["run", SMALL, "--out", str(out), "-q", "--set", "duration=4.0", "--set", 'mpc.solver="fast"'])
    assert code == 0, err
    check_player(out, 2)
    dom = (out / "report.html").read_text()
    assert "data:image/png;base64," in dom and "<script src" not in dom and "http://" not in dom.split("<h2>Scenario")[0]


def test_a_cascade_runs_report_plays_it_in_three_dimensions(tmp_path, run_main):
    need_browser()
    out = tmp_path / "quad"
    code, _, err = run_main(["run", "scenarios/quad-4.toml", "--out", str(out), "-q", "--set", "duration=3.0"])
    assert code == 0, err
    check_player(out, 3)


def test_a_sweeps_report_lists_every_configuration(tmp_path, run_main):
    need_browser()
    sweep = tmp_path / "tiny.toml"
    sweep.write_text(textwrap.dedent(f"""
        name = "tiny"
        base = "{(Path.cwd() / SMALL).as_posix()}"
        seed = 3
        [grid]
        "mpc.avoidance" = ["exponential", "set"]
        [[series]]
        label = "single"
        trials = 2
        set = {{ "duration" = 1.0, "mpc.solver" = "fast", "robots.count" = 4 }}
    """))
    out = tmp_path / "sweep"
    code, _, err = run_main(["sweep", str(sweep), "--out", str(out), "--workers", "1"])
    assert code == 0, err
    code, _, err = run_main(["report", str(out)])
    assert code == 0, err
    dom, _, errors, console = open_page(out / "report.html")
    assert errors.strip() == "" and console == []
    table = re.search(r'<div id="ct-configurations">(.*?)</div>', dom, re.S).group(1)
    assert "single exponential" in table and "single set" in table
    trials = re.search(r'<div id="ct-trials">(.*?)</div>', dom, re.S).group(1)
    assert dom.count("<img") >= 2 and trials.count("<tr>") == 1 + 4  # the header and the 2 x 2 trials


def test_reports_refuse_what_is_not_a_run_or_a_sweep(tmp_path, run_main):
    code, _, err = run_main(["report", str(tmp_path)])
    assert code == 2 and "neither a run" in err and not (tmp_path / "report.html").exists()
    from curvetrack.scenario.load import load_scenario

    (tmp_path / "metrics.json").write_text("{}")
    (tmp_path / "scenario.json").write_text('{"kind": "dmpc"}')
    (tmp_path / "trajectory.npz").write_bytes(b"not an npz")
    code, _, err = run_main(["report", str(tmp_path)])
    assert code == 2 and "scenario.json: damaged (curve:" in err and len(err.strip().splitlines()) == 1
    (tmp_path / "scenario.json").write_text(json.dumps(load_scenario(SMALL).model_dump(mode="json")))
    code, _, err = run_main(["report", str(tmp_path)])
    assert code == 2 and "trajectory.npz" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "report.html").exists()
    code, _, err = run_main(["report", str(tmp_path / "missing")])
    assert code == 2 and "not a directory" in err


def test_no_report_leaves_none_behind(tmp_path, run_main):
    out = tmp_path / "run"
    for extra in ([], ["--no-report"]):
        code, _, err = run_main(["run", SMALL, "--out", str(out), "-q", "--no-plots", "--set", "duration=1.0", "--set",
                                 'mpc.solver="fast"', *extra])
        assert code == 0, err
        assert (out / "report.html").exists() == (not extra)


def test_the_browser_check_sees_console_messages_and_script_errors(tmp_path):
    """The checks above are not vacuous: a page that logs and throws is caught by both."""
    page = tmp_path / "bad.html"
    page.write_text('<html><body><pre id="ct-errors"></pre><script>window.addEventListener("error", function (e) {'
                    'document.getElementById("ct-errors").textContent += e.message; });'
                    'console.log("hello"); undefinedFunction();</script></body></html>')
    _, _, errors, console = open_page(page)
    assert "undefinedFunction" in errors and any("hello" in line for line in console)


def test_a_report_draws_the_obstacles_where_they_are(tmp_path, run_main):
    """The moving obstacle's drawn centre, read back at three frames, is its path's value then."""
    need_browser()
    out = tmp_path / "moving"
    code, _, err = run_main(["run", "scenarios/dmpc-moving-obstacle.toml", "--out", str(out), "-q",
                             "--set", "duration=6.0", "--set", "robots.count=4"])
    assert code == 0, err
    trajectory = np.load(out / "trajectory.npz")
    frames = frames_of(len(trajectory["t"]))
    drawn = {}
    for k in (0, len(frames) // 2, len(frames) - 1):
        _, state, errors, console = open_page(out / "report.html", f"#frame={k}")
        assert errors.strip() == "" and console == [], (errors, console)
        t = trajectory["t"][frames[k]]
        expected = [2.5 * np.cos(0.13 * t + 3.1416), 0.3 * np.sin(0.1 * t)]
        assert np.allclose(state["obstacles"][0], expected, atol=6e-4)
        drawn[k] = state["obstacles"][0]
    assert not np.allclose(drawn[0], drawn[len(frames) - 1])  # it moved with the slider
