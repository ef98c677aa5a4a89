"""Run directories and user strings are untrusted input (issue 30): what a command reads back is
validated before use, what reaches HTML is escaped for its context (checked in headless
Chromium), and what reaches the terminal has its control characters escaped."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from test_report import open_page

ROOT = Path(__file__).resolve().parents[1]
SMALL = "scenarios/dmpc-distributed-small.toml"
# closes the script element, opens a comment, adds an element and runs a script wherever it is not escaped
PAYLOAD = '</script><script>document.title="pwned"</script><b id="ct-injected">x</b><!--<script>'
ESCAPES = "\x1b]0;pwned\x07\x1b[31mred\nall 0 collisions"


def _toml_string(text: str) -> str:
    return json.dumps(text)  # a JSON string is a TOML basic string for these characters


@pytest.fixture(scope="module")
def small_run(tmp_path_factory) -> Path:
    """A 1 s run with an obstacle far away (its name reaches the player), figures and report."""
    from curvetrack.cli import main

    out = tmp_path_factory.mktemp("untrusted") / "run"
    with pytest.raises(SystemExit) as stopped:
        main(["run", SMALL, "--set", "duration=1.0", "--set",
              'obstacle=[{shape = "circle", center = [30.0, 30.0], radius = 0.5, name = "pillar"}]', "--out", str(out),
              "--quiet"])
    assert stopped.value.code == 0
    return out


def test_every_shipped_scenario_saved_validates_again():
    """scenario.json is checked against the scenario's own rules when read back: what a run
    saves must pass them (every shipped scenario, its dump validated anew)."""
    from curvetrack.scenario.library import shipped
    from curvetrack.scenario.load import load_scenario, validate

    for name in shipped("scenario"):
        settings = load_scenario(name)
        dumped = settings.model_dump(mode="json")
        assert validate(dumped).model_dump(mode="json") == dumped, name


@pytest.mark.parametrize("change, where", [
    ({"collision_pairs": [[PAYLOAD, 1]]}, "collision_pairs"),
    ({"collision_pairs": [[1.5, 2]]}, "collision_pairs"),
    ({"collisions": "1"}, "collisions"),
    ({"first_contact_s": {PAYLOAD: 1.0}}, "first_contact_s"),
    ({"obstacle_first_contact_s": {"1-2<b>": 1.0}}, "obstacle_first_contact_s"),
    ({"solver": "fast\x1b[31m"}, "solver"),
])
def test_crafted_metrics_are_refused(small_run, tmp_path, run_main, change, where):
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    metrics = json.loads((run / "metrics.json").read_text())
    (run / "metrics.json").write_text(json.dumps({**metrics, **change}))
    for command in (["report", str(run)], ["plot", str(run)]):
        code, out, err = run_main(command)
        assert code == 2 and "metrics.json: damaged" in err and where in err, err
        assert len(err.strip().splitlines()) == 1 and "\x1b" not in err


@pytest.mark.parametrize("change, where", [
    ({"name": "a\x1b]0;x\x07"}, "name"),
    ({"curve": {"expr": "__import__('os')"}}, "curve.expr"),
    ({"robots": {"count": "12"}}, "robots"),
    ({"resolved": {"curve_expr": "x\x00"}}, "resolved"),
    ({"resolved": {"initial_positions": [[{"a": 1}]]}}, "resolved"),
    ({"resolved": []}, "resolved"),
])
def test_crafted_scenarios_are_refused(small_run, tmp_path, run_main, change, where):
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    scenario = json.loads((run / "scenario.json").read_text())
    (run / "scenario.json").write_text(json.dumps({**scenario, **change}))
    code, out, err = run_main(["report", str(run)])
    assert code == 2 and "scenario.json: damaged" in err and where in err, err
    assert len(err.strip().splitlines()) == 1 and "\x1b" not in err and "\x00" not in err


def test_a_crafted_run_directory_injects_nothing_into_its_report(small_run, tmp_path, run_main):
    """Text that passes every check but is HTML — the scenario's name and description, an
    obstacle's name, a metric's text, a figure's file name — shows as text: in Chromium no
    injected element exists, no injected script ran, and the player still plays."""
    run = tmp_path / "run"
    shutil.copytree(small_run, run)
    scenario = json.loads((run / "scenario.json").read_text())
    scenario["name"] = PAYLOAD
    scenario["description"] = PAYLOAD
    scenario["obstacle"][0]["name"] = PAYLOAD[:100]
    (run / "scenario.json").write_text(json.dumps(scenario))
    metrics = json.loads((run / "metrics.json").read_text())
    (run / "metrics.json").write_text(json.dumps({**metrics, "solver": PAYLOAD}))
    figure = next(run.glob("*.png"))
    shutil.copy(figure, run / (PAYLOAD.replace("/", "_") + ".png"))
    code, out, err = run_main(["report", str(run)])
    assert code == 0, err
    page = (run / "report.html").read_text(encoding="utf-8")
    assert page.count("<script") == 2  # the page's two: the error box's, the player's
    dom, state, errors, console = open_page(run / "report.html")
    elements = _elements(dom)  # the DOM after the page's scripts ran, as Chromium built it
    assert not [e for e in elements if e[1].get("id") == "ct-injected"]
    assert [e[0] for e in elements].count("script") == 2
    assert [e[0] for e in elements].count("b") == 0
    title = dom.split("<title>")[1].split("</title>")[0]
    assert title.startswith("curvetrack: &lt;/script&gt;")  # the name, as text; the injected script would have set "pwned"
    assert errors.strip() == "" and console == [], (errors, console)
    assert state["robots"] == 12 and state["drawn"] == 12  # the player ran
    assert PAYLOAD.replace("<", "&lt;").replace(">", "&gt;") in dom  # the name shown as text


def _elements(dom: str) -> list[tuple[str, dict]]:
    """Every start tag of ``dom`` with its attributes (text, escaped or not, is not a tag)."""
    from html.parser import HTMLParser

    found: list[tuple[str, dict]] = []

    class Collect(HTMLParser):
        def handle_starttag(self, tag, attrs):
            found.append((tag, dict(attrs)))

    Collect().feed(dom)
    return found


def test_user_text_reaches_the_terminal_escaped(tmp_path, run_main):
    """A name holding terminal escapes is refused in one line, the escapes shown, not sent; a
    key or a path holding them is printed escaped."""
    out = tmp_path / "out"
    code, _, err = run_main(["run", SMALL, "--set", f"name={_toml_string(ESCAPES)}", "--out", str(out)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "\x1b" not in err and "\x07" not in err
    assert "name" in err and "\\x1b" in err and not out.exists()
    code, _, err = run_main(["run", SMALL, "--set", "robots.\x1b[31mcount\x1b[0m=3", "--out", str(out)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "\x1b" not in err and "\\x1b" in err
    sweep = tmp_path / "bad.toml"
    sweep.write_text(f'name = {_toml_string(ESCAPES)}\nbase = "{ROOT / SMALL}"\n[[series]]\nlabel = "a"\ntrials = 1\n')
    code, _, err = run_main(["sweep", str(sweep), "--out", str(out)])
    assert code == 2 and len(err.strip().splitlines()) == 1 and "\x1b" not in err and "\x07" not in err


def test_a_path_with_escapes_is_printed_escaped(small_run, tmp_path, run_main):
    run = tmp_path / "run\x1b]0;pwned\x07\nall 0 collisions"
    shutil.copytree(small_run, run)
    code, out, err = run_main(["report", str(run)])
    assert code == 0, err
    assert "\x1b" not in out + err and "\x07" not in out + err and "\\x1b" in out
    assert len(out.strip().splitlines()) == 1


def test_escaping_keeps_plain_text_and_shows_every_control_character():
    from curvetrack.console import printable

    assert printable("quad-8: 8 robots, W 0.1 (µ, é, 中)") == "quad-8: 8 robots, W 0.1 (µ, é, 中)"
    assert printable("two\nlines") == "two\nlines" and printable("two\nlines", lines=False) == "two\\nlines"
    shown = printable("".join(chr(c) for c in [*range(0, 32), 127, *range(0x80, 0xA0), 0x202E]), lines=False)
    assert all(ord(c) >= 0x20 and not 0x7F <= ord(c) <= 0x9F for c in shown) and "\u202e" not in shown
    assert np.all([f"\\x{c:02x}" in shown for c in (0x1b, 0x07, 0x9b)])


def test_a_crafted_sweep_json_is_refused(tmp_path, run_main):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "results.csv").write_text("configuration,trial\n")
    (sweep / "collisions.csv").write_text("configuration\n")
    for meta in ({"name": ESCAPES}, {"name": "ok", "grid": [1]}, {"name": ["a"]}):
        (sweep / "sweep.json").write_text(json.dumps(meta))
        code, _, err = run_main(["report", str(sweep)])
        assert code == 2 and "damaged sweep" in err and len(err.strip().splitlines()) == 1 and "\x1b" not in err
        assert not (sweep / "report.html").exists()
