"""Self-contained HTML reports of runs and sweeps: one file that opens offline in any browser
(scripts, data and figures inlined), for people who would rather watch than read.

- A run: an interactive player — play/pause, a time slider, the speed, neighbour links within
  range (toggle), robots coloured by their distance to the curve or by theta, hover a robot for
  its id, theta, neighbours and distance, collisions marked from their first contact — then the
  run's figures, its metrics and its scenario. Planar runs are drawn from above; cascade and
  tracking runs in a 3-D view that the mouse rotates, with the moving curve (or the reference).
- A sweep: its box plots, the table per configuration and every trial's W(t_f) and collisions.

Decimation: at most ``MAX_FRAMES`` frames (every k-th sample, the last one always kept),
positions rounded to 1 mm, and no more frames than fit the page into ``max_bytes`` (default
``MAX_BYTES``, 20 MB: issue 30 found a 5000-robot run of 60 s giving 101 MB, 37 s to write and
38 s for a browser to open; ``benchmarks/outputs.py --robots 5000 --duration 60``); a run too
large for even two frames is refused (:class:`ReportTooLarge`). The page puts the frame shown,
and the positions it drew, in ``<pre id="ct-state">`` (JSON) and any script error in ``<pre id="ct-errors">``; ``#frame=K``
in the address opens frame K (the tests read both back in headless Chromium).
"""

from __future__ import annotations

import base64
import html
import json
import math
from importlib import resources
from pathlib import Path
from typing import Optional

import numpy as np

from curvetrack.storage import atomic_path

__all__ = ["run_page", "sweep_page", "tune_page", "readable", "MAX_FRAMES", "MAX_BYTES", "ReportTooLarge"]

MAX_FRAMES = 1200
MAX_BYTES = 20 * 2**20  # a report's size at most, by default (--max-size 20M)
_BYTES_PER_NUMBER = 9  # a rounded number in the player's JSON, with its separator (at most; measured 6-8)


class ReportTooLarge(ValueError):
    """A run whose report cannot fit its size limit even with two frames (one line)."""
CURVE_SAMPLES = 24  # times at which a moving (cascade) curve is drawn; the player shows the nearest


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}"><figcaption>' \
           f"{html.escape(path.name)}</figcaption></figure>"


def _rounded(array: np.ndarray, digits: int = 3) -> list:
    """Nested lists of ``array`` rounded to ``digits``, a non-finite value as None (JSON null)."""
    array = np.round(np.asarray(array, dtype=float), digits)
    finite = np.isfinite(array)
    if finite.all():
        return array.tolist()
    shown = array.astype(object)  # only where something is not finite: None in its place
    shown[~finite] = None
    return shown.tolist()


def _stride(count: int, limit: int = MAX_FRAMES) -> int:
    return max(1, math.ceil(count / max(1, limit)))


def _frames(count: int, limit: int = MAX_FRAMES) -> np.ndarray:
    stride = _stride(count, limit)
    frames = np.arange(0, count, stride)
    return frames if frames[-1] == count - 1 else np.append(frames, count - 1)


def _planar_curve(expr: str, lo: np.ndarray, hi: np.ndarray) -> list:
    from curvetrack.views.plots import contour_lines

    return [_rounded(line) for line in contour_lines(expr, (lo[0], hi[0], lo[1], hi[1]))]


def _numbers_per_frame(result) -> int:
    """How many numbers each frame adds to the player's data (positions, theta, distance, heading,
    obstacle centres, t and W)."""
    position = np.asarray(result.position)
    robots, dim = position.shape[1], position.shape[2]
    per_robot = dim + 1 + (2 if "theta" in result.arrays else 0) + (1 if "heading" in result.arrays else 0)
    obstacles = len(result.scenario.get("obstacle", []) or [])
    return robots * per_robot + obstacles * dim + 2


def _player_data(result, limit: int = MAX_FRAMES) -> dict:
    """What the player draws, from a loaded :class:`~curvetrack.experiments.result.RunResult`
    (at most ``limit`` frames)."""
    t, position = np.asarray(result.t, dtype=float), np.asarray(result.position, dtype=float)
    frames = _frames(len(t), limit)
    scenario, metrics = result.scenario, result.metrics
    robots = scenario.get("robots", {})
    dim = position.shape[2]
    flat = position[np.isfinite(position).all(axis=2)].reshape(-1, dim) if position.size else np.zeros((1, dim))
    lo, hi = flat.min(axis=0) - 1.0, flat.max(axis=0) + 1.0
    data = {
        "kind": result.kind, "dim": dim, "t": _rounded(t[frames], 4), "position": _rounded(position[frames]),
        "radius": float(robots.get("radius", 0.3)), "range": float(robots.get("range", 0.0) or 0.0),
        "bounds": [_rounded(lo), _rounded(hi)], "collisions": [list(pair) for pair in metrics.collision_pairs],
        "first_contact": metrics.first_contact_s, "frames_of": len(t), "curves": [], "curve_times": [],
        "W": _rounded(np.asarray(result.arrays["W"], dtype=float)[frames], 6) if "W" in result.arrays else None,
        "theta": None, "distance": None,
    }
    if "theta" in result.arrays:  # (T-1, N, 2): the theta applied from each sample on
        theta = np.asarray(result.arrays["theta"], dtype=float)
        data["theta"] = _rounded(theta[np.minimum(frames, len(theta) - 1)], 4)
    resolved = scenario.get("resolved", {})
    if dim == 2 and "curve_expr" in resolved:
        from curvetrack.views.plots import curve_distance

        data["distance"] = _rounded(curve_distance(resolved["curve_expr"], position[frames]))
        data["curves"] = [_planar_curve(resolved["curve_expr"], lo, hi)]
        data["curve_times"] = [0.0]
    elif dim == 3 and "curve" in scenario and "alpha1" in scenario["curve"]:
        from curvetrack.curves.spatial import space_curve_from_expressions
        from curvetrack.views.plots import curve_points_3d

        curve = space_curve_from_expressions(scenario["curve"]["alpha1"], scenario["curve"]["alpha2"])
        times = np.linspace(t[0], t[-1], CURVE_SAMPLES) if len(t) > 1 else t[:1]
        data["curves"] = [[_rounded(line[:: max(1, len(line) // 200)]) for line in
                           curve_points_3d(curve, float(time), (lo[0], hi[0], lo[1], hi[1]), resolution=160)]
                          for time in times]
        data["curve_times"] = _rounded(times, 4)
        if "alpha" in result.arrays:
            alpha = np.asarray(result.arrays["alpha"], dtype=float)[frames]
            data["distance"] = _rounded(np.linalg.norm(alpha, axis=-1))
    elif dim == 3 and "reference_position" in result.arrays:  # tracking: the reference path of each vehicle
        reference = np.asarray(result.arrays["reference_position"], dtype=float)
        data["curves"] = [[_rounded(reference[frames, i]) for i in range(reference.shape[1])]]
        data["curve_times"] = [0.0]
    data.update(_obstacle_data(result, t[frames], dim))
    if "heading" in result.arrays:  # unicycles: psi (F, N) [rad]
        data["heading"] = _rounded(np.asarray(result.arrays["heading"], dtype=float)[frames], 4)
    return data


def _wireframe(obstacles, k: int) -> list:
    """Obstacle k's outline about its centre: one closed polyline in the plane; in 3-D the
    lines of a wireframe (rings and edges)."""
    body = obstacles.bodies[k]
    if obstacles.dim == 2:
        return [_rounded(obstacles.outline(k, np.zeros(2)))]
    ring = obstacles.outline(k, np.zeros(2), points=33)  # the footprint
    if body.shape == "sphere":
        a = np.linspace(0, 2 * np.pi, 33)
        r = body.radius
        return [_rounded(np.column_stack([r * np.cos(a), r * np.sin(a), 0 * a])),
                _rounded(np.column_stack([r * np.cos(a), 0 * a, r * np.sin(a)])),
                _rounded(np.column_stack([0 * a, r * np.cos(a), r * np.sin(a)]))]
    h = body.half[2]
    lines = [_rounded(np.column_stack([ring, np.full(len(ring), z)])) for z in (-h, h)]
    corners = ring[:-1] if body.shape == "box" else ring[:-1:8]
    lines += [_rounded(np.array([[x, y, -h], [x, y, h]])) for x, y in corners]
    return lines


def _obstacle_data(result, times: np.ndarray, dim: int) -> dict:
    """The obstacles the player draws: each one's outline about its centre, the centres at every
    frame (F, O, dim), their names, and the robot-obstacle contacts (nothing without obstacles)."""
    from curvetrack.views.plots import obstacles_of

    obstacles = obstacles_of(result)
    if obstacles is None or obstacles.dim != dim:
        return {"obstacles": []}
    centres = obstacles.centres(times) if len(times) else np.zeros((0, len(obstacles), dim))
    return {"obstacles": [{"name": obstacles.names[k], "lines": _wireframe(obstacles, k)} for k in range(len(obstacles))],
            "obstacle_centres": _rounded(centres), "obstacle_contacts": result.metrics.obstacle_first_contact_s}


def _decimation(shown: int, samples: int, stride: int, fitted: Optional[int] = None) -> str:
    if stride == 1:
        return f"All {samples} samples."
    why = f" (to keep the page within {fitted / 2**20:.3g} MB)" if fitted is not None else ""
    return f"{shown} frames: every {stride}th of {samples} samples, and the last{why}."


def _page(title: str, body: str, script: str = "") -> str:
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_asset("report.css")}</style></head>
<body><pre id="ct-errors" hidden></pre>
<script>window.addEventListener("error", function (e) {{ var box = document.getElementById("ct-errors");
box.hidden = false; box.textContent += (e.message || String(e)) + "\\n"; }});</script>
<h1>{html.escape(title)}</h1>
{body}
{script}
</body></html>
"""


def _asset(name: str) -> str:
    """A file shipped beside this module (the player's script, the page's style)."""
    return resources.files("curvetrack.views").joinpath(name).read_text(encoding="utf-8")


_SCRIPT_SAFE = {ord("<"): "\\u003c", ord(">"): "\\u003e", ord("&"): "\\u0026", 0x2028: "\\u2028",
                0x2029: "\\u2029"}


def _script_json(data) -> str:
    """JSON safe inside a <script> element: <, > and & as JSON escapes (the same string to the
    script), so that no "</script>" closes the element and no "<!--" changes how it is parsed;
    U+2028 and U+2029 escaped as well (line ends to older JavaScript)."""
    return json.dumps(data, separators=(",", ":")).translate(_SCRIPT_SAFE)


def _table(rows: list[dict], columns: Optional[list[str]] = None) -> str:
    columns = columns or (list(rows[0]) if rows else [])
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def readable(value) -> str:
    """A metric as a person reads it: numbers to four significant figures, yes / no, "-" for
    nothing, a spread as "median 0.04, p95 0.05, ...", a short list inline, a long one counted."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return format(value, ".4g")
    if isinstance(value, dict):
        return ", ".join(f"{key} {readable(item)}" for key, item in value.items()) or "-"
    if isinstance(value, (list, tuple)):
        if len(value) > 12:
            return f"{len(value)} values"
        return "[" + ", ".join(readable(item) for item in value) + "]"
    return str(value)


def _cell(text: str) -> str:
    """A CSV cell shown as a number to four significant figures where it is one."""
    try:
        number = float(text)
    except (TypeError, ValueError):
        return text
    return text if text.lstrip("-").isdigit() else format(number, ".4g")


def run_page(result, target: Path, figures: Path, max_bytes: int = MAX_BYTES) -> Path:
    """Write the report of a run (a loaded :class:`~curvetrack.experiments.result.RunResult`) to
    ``target``, with the figures (PNG) found in ``figures``, in at most ``max_bytes``: the frames
    decimated to fit (estimated from the run's size before anything is built, checked after);
    :class:`ReportTooLarge` if even two frames do not fit."""
    pictures = "".join(_image(p) for p in sorted(Path(figures).glob("*.png")))
    scenario_text = html.escape(json.dumps(result.scenario, indent=2))
    # the page but the frames: figures, scenario, script, style, and some 50 kB (curves, metrics)
    fixed = len(pictures) + len(scenario_text) + len(_asset("player.js")) + len(_asset("report.css")) + 50_000
    per_frame = _numbers_per_frame(result) * _BYTES_PER_NUMBER
    samples = len(result.t)
    limit = int(min(MAX_FRAMES, max(samples, 1), max(2, (max_bytes - fixed) // per_frame)))
    while True:  # at most a few passes: each drops the frames the excess holds, down to two
        page = _run_page_text(result, pictures, scenario_text, limit, max_bytes, Path(target).parent.name)
        size = len(page.encode("utf-8"))
        if size <= max_bytes:
            return _write(Path(target), page)
        if limit <= 2:
            raise ReportTooLarge(
                f"--max-size: the report of {result.position.shape[1]} robots needs {size / 2**20:.3g} MB with "
                f"{len(_frames(samples, limit))} frames, over the limit of {max_bytes / 2**20:.3g} MB "
                "(raise --max-size)")
        shown = len(_frames(samples, limit))  # the estimate was low: as many frames fewer as the excess holds
        limit = max(2, min(limit - 1, shown - math.ceil((size - max_bytes) / per_frame) - 1))


def _run_page_text(result, pictures: str, scenario_text: str, limit: int, max_bytes: int, fallback: str) -> str:
    data = _player_data(result, limit)
    metric_rows = [{"metric": key, "value": readable(value)} for key, value in result.metrics.to_json().items()]
    stride = _stride(data["frames_of"], limit)
    fitted = max_bytes if stride > _stride(data["frames_of"]) else None
    body = f"""<p class="summary">{html.escape(result.summary())}</p>
<div id="ct-player"><canvas id="ct-canvas" width="760" height="620"></canvas><div id="ct-tip" hidden></div>
<div class="controls"><button id="ct-play">Play</button>
<input id="ct-slider" type="range" min="0" max="{len(data['t']) - 1}" value="0" step="1">
<span id="ct-time">t = 0 s</span>
<label>speed <select id="ct-speed"><option>0.5</option><option selected>1</option><option>2</option><option>5</option>
<option>10</option></select></label>
<label><input id="ct-links" type="checkbox" checked> neighbour links</label>
<label>colour <select id="ct-colour"><option value="distance">distance to the curve</option>
<option value="theta">theta_2 (circulation)</option><option value="id">robot</option></select></label></div>
<p class="hint">{'Drag to rotate. ' if data['dim'] == 3 else ''}Hover a robot for its id, theta, neighbours and distance.
{_decimation(len(data['t']), data['frames_of'], stride, fitted)}</p></div>
<h2>Figures</h2><div class="figures">{pictures or '<p>No figures were drawn (--no-plots).</p>'}</div>
<h2>Metrics</h2>{_table(metric_rows)}
<h2>Scenario</h2><pre class="scenario">{scenario_text}</pre>"""
    script = "<script>var CT_DATA = " + _script_json(data) + ";\n" + _asset("player.js") + "</script>"
    name = result.scenario.get("name") or fallback
    return _page(f"curvetrack: {name}", body, script)


def sweep_page(sweep, target: Path) -> Path:
    """Write the report of a sweep (a loaded :class:`~curvetrack.studies.sweep.SweepResult`) to
    ``target``: its configurations, box plots and trials."""
    headers, cells = sweep.table()
    rows = [dict(zip(headers, row)) for row in cells]
    trials = [{key: _cell(value) for key, value in trial.items()} for trial in sweep.trials]
    keep = [c for c in ("configuration", "trial", "seed", "collisions", "min_pair_distance", "W_final",
                        "safety_interventions") if trials and c in trials[0]]
    figures = "".join(_image(p) for p in sorted(sweep.directory.glob("*.png")))
    body = f"""<p class="summary">{len(rows)} configurations, {len(trials)} trials.</p>
<h2>Configurations</h2><div id="ct-configurations">{_table(rows, headers)}</div>
<h2>Box plots</h2><div class="figures">{figures}</div>
<h2>Trials</h2><div id="ct-trials">{_table(trials, keep)}</div>"""
    return _write(Path(target), _page(f"curvetrack sweep: {sweep.name}", body))


def _score_cells(score: Optional[dict], objectives: list[str]) -> dict:
    if score is None:
        return {name: "-" for name in objectives} | {"collisions": "-", "runs": "-"}
    return {name: readable(score["values"][name]) for name in objectives} | {"collisions": score["collisions"],
                                                                            "runs": score["runs"]}


def tune_page(summary: dict, target: Path, figures: list) -> Path:
    """Write the report of a tuning study (the dict of tune.json) to ``target``: the Pareto front,
    the chosen settings against the base scenario's on the held-out seeds, every trial."""
    objectives = list(summary["objectives"])
    chosen = summary.get("chosen")
    pictures = "".join(_image(Path(p)) for p in figures)
    texts = "".join(f"<li><b>{html.escape(n)}</b>: {html.escape(t)}</li>" for n, t in summary["objective_texts"].items())
    compare = []
    if chosen is not None:
        compare.append({"settings": f"chosen (trial {chosen['number']}), tuning seeds",
                        **_score_cells(chosen["tuning"], objectives)})
        compare.append({"settings": "chosen, held-out seeds", **_score_cells(chosen["held_out"], objectives)})
    compare.append({"settings": "base scenario, held-out seeds", **_score_cells(summary["base"]["held_out"],
                                                                                 objectives)})
    params = [{"setting": key, "chosen": readable(value), "base": readable(summary["base"]["params"].get(key))}
              for key, value in (chosen["params"] if chosen else summary["base"]["params"]).items()]
    trials = [{"trial": t["number"], **{n: readable(t["values"][n]) for n in objectives}, "collisions": t["collisions"],
               **{k: readable(v) for k, v in t["params"].items()}} for t in summary["trials"]]
    body = f"""<p class="summary">{summary['trials_finished']} trials of {summary['seeds']} seeds each;
{'no feasible trial (every one collided)' if chosen is None else f"chosen: trial {chosen['number']}"}.</p>
<ul>{texts}</ul>
<h2>Pareto front</h2><div class="figures">{pictures}</div>
<h2>Chosen against the base</h2>{_table(compare)}
<h2>Settings</h2>{_table(params, ["setting", "chosen", "base"])}
<h2>Trials</h2>{_table(trials)}"""
    return _write(Path(target), _page(f"curvetrack tune: {summary['name']}", body))


def _write(target: Path, text: str) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as temporary:
        Path(temporary).write_text(text, encoding="utf-8")
    return target
