"""Self-contained HTML reports of runs and sweeps: one file that opens offline in any browser
(scripts, data and figures inlined), for people who would rather watch than read.

- A run: an interactive player — play/pause, a time slider, the speed, neighbour links within
  range (toggle), robots coloured by their distance to the curve or by theta, hover a robot for
  its id, theta, neighbours and distance, collisions marked from their first contact — then the
  run's figures, its metrics and its scenario. Planar runs are drawn from above; cascade and
  tracking runs in a 3-D view that the mouse rotates, with the moving curve (or the reference).
- A sweep: its box plots, the table per configuration and every trial's W(t_f) and collisions.

Decimation: at most ``MAX_FRAMES`` frames (every k-th sample, the last one always kept),
positions rounded to 1 mm. The page puts the frame shown, and the positions it drew, in
``<pre id="ct-state">`` (JSON) and any script error in ``<pre id="ct-errors">``; ``#frame=K``
in the address opens frame K (the tests read both back in headless Chromium).
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
from pathlib import Path
from typing import Optional

import numpy as np

from curvetrack.storage import atomic_path

__all__ = ["run_report", "sweep_report", "MAX_FRAMES", "ReportError"]

MAX_FRAMES = 1200
CURVE_SAMPLES = 24  # times at which a moving (cascade) curve is drawn; the player shows the nearest


class ReportError(ValueError):
    """A directory that is neither a run nor a sweep (one line)."""


def _image(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(path.stem)}" src="data:image/png;base64,{data}"><figcaption>' \
           f"{html.escape(path.name)}</figcaption></figure>"


def _rounded(array: np.ndarray, digits: int = 3) -> list:
    array = np.where(np.isfinite(array), np.round(np.asarray(array, dtype=float), digits), np.nan)
    return json.loads(json.dumps(array.tolist()).replace("NaN", "null"))


def _frames(count: int) -> np.ndarray:
    stride = max(1, math.ceil(count / MAX_FRAMES))
    frames = np.arange(0, count, stride)
    return frames if frames[-1] == count - 1 else np.append(frames, count - 1)


def _planar_curve(expr: str, lo: np.ndarray, hi: np.ndarray) -> list:
    from curvetrack.plots import contour_lines

    return [_rounded(line) for line in contour_lines(expr, (lo[0], hi[0], lo[1], hi[1]))]


def _player_data(result) -> dict:
    """What the player draws, from a loaded :class:`~curvetrack.experiments.result.RunResult`."""
    t, position = np.asarray(result.t, dtype=float), np.asarray(result.position, dtype=float)
    frames = _frames(len(t))
    scenario, metrics = result.scenario, result.metrics
    robots = scenario.get("robots", {})
    dim = position.shape[2]
    flat = position[np.isfinite(position).all(axis=2)].reshape(-1, dim) if position.size else np.zeros((1, dim))
    lo, hi = flat.min(axis=0) - 1.0, flat.max(axis=0) + 1.0
    data = {
        "kind": result.kind, "dim": dim, "t": _rounded(t[frames], 4), "position": _rounded(position[frames]),
        "radius": float(robots.get("radius", 0.3)), "range": float(robots.get("range", 0.0) or 0.0),
        "bounds": [_rounded(lo), _rounded(hi)], "collisions": metrics.get("collision_pairs", []),
        "first_contact": metrics.get("first_contact_s", {}), "frames_of": len(t), "curves": [], "curve_times": [],
        "W": _rounded(np.asarray(result.arrays["W"], dtype=float)[frames], 6) if "W" in result.arrays else None,
        "theta": None, "distance": None,
    }
    if "theta" in result.arrays:  # (T-1, N, 2): the theta applied from each sample on
        theta = np.asarray(result.arrays["theta"], dtype=float)
        data["theta"] = _rounded(theta[np.minimum(frames, len(theta) - 1)], 4)
    resolved = scenario.get("resolved", {})
    if dim == 2 and "curve_expr" in resolved:
        from curvetrack.plots import curve_distance

        data["distance"] = _rounded(curve_distance(resolved["curve_expr"], position[frames]))
        data["curves"] = [_planar_curve(resolved["curve_expr"], lo, hi)]
        data["curve_times"] = [0.0]
    elif dim == 3 and "curve" in scenario and "alpha1" in scenario["curve"]:
        from curvetrack.curves.spatial import space_curve_from_expressions
        from curvetrack.plots import curve_points_3d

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
    return data


def _decimation(shown: int, samples: int) -> str:
    stride = max(1, math.ceil(samples / MAX_FRAMES))
    return f"All {samples} samples." if stride == 1 else f"{shown} frames: every {stride}th of {samples} samples, and the last."


def _page(title: str, body: str, script: str = "") -> str:
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_STYLE}</style></head>
<body><pre id="ct-errors" hidden></pre>
<script>window.addEventListener("error", function (e) {{ var box = document.getElementById("ct-errors");
box.hidden = false; box.textContent += (e.message || String(e)) + "\\n"; }});</script>
<h1>{html.escape(title)}</h1>
{body}
{script}
</body></html>
"""


def _table(rows: list[dict], columns: Optional[list[str]] = None) -> str:
    columns = columns or (list(rows[0]) if rows else [])
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(str(r.get(c, '')))}</td>" for c in columns) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def run_report(directory: Path, out: Optional[Path] = None) -> Path:
    """Write the report of the run in ``directory`` (default ``directory/report.html``)."""
    from curvetrack.experiments.result import RunDirectoryError, RunResult

    directory = Path(directory)
    try:
        result = RunResult.load(directory)
    except RunDirectoryError as error:
        raise ReportError(str(error)) from None
    data = _player_data(result)
    metrics = result.metrics
    figures = "".join(_image(p) for p in sorted(directory.glob("*.png")))
    summary = html.escape(result.summary())
    metric_rows = [{"metric": k, "value": json.dumps(v) if isinstance(v, (dict, list)) else v}
                   for k, v in metrics.items() if not (isinstance(v, list) and len(v) > 40)]
    body = f"""<p class="summary">{summary}</p>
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
{_decimation(len(data['t']), data['frames_of'])}</p></div>
<h2>Figures</h2><div class="figures">{figures or '<p>No figures were drawn (--no-plots).</p>'}</div>
<h2>Metrics</h2>{_table(metric_rows)}
<h2>Scenario</h2><pre class="scenario">{html.escape(json.dumps(result.scenario, indent=2))}</pre>"""
    script = "<script>var CT_DATA = " + json.dumps(data, separators=(",", ":")) + ";\n" + _PLAYER + "</script>"
    target = Path(out) if out is not None else directory / "report.html"
    return _write(target, _page(f"curvetrack: {result.scenario.get('name') or directory.name}", body, script))


def sweep_report(directory: Path, out: Optional[Path] = None) -> Path:
    """Write the report of the sweep in ``directory`` (default ``directory/report.html``)."""
    from curvetrack.experiments.report import sweep_markdown

    directory = Path(directory)
    needed = [directory / name for name in ("collisions.csv", "results.csv")]
    if not all(p.is_file() for p in needed):
        raise ReportError(f"{directory}: neither a run (metrics.json) nor a sweep (collisions.csv, results.csv)")
    try:
        with open(directory / "results.csv", encoding="utf-8") as handle:
            trials = list(csv.DictReader(handle))
        table = sweep_markdown(directory)
    except (OSError, ValueError, KeyError, csv.Error) as error:
        raise ReportError(f"{directory}: damaged sweep ({type(error).__name__})") from None
    lines = [line for line in table.splitlines() if not set(line) <= set("|-")]
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    rows = [dict(zip(header, [c.strip() for c in line.strip("|").split("|")])) for line in lines[1:]]
    keep = [c for c in ("configuration", "trial", "seed", "collisions", "min_pair_distance", "W_final", "safety_interventions")
            if trials and c in trials[0]]
    figures = "".join(_image(p) for p in sorted(directory.glob("*.png")))
    name = json.loads((directory / "sweep.json").read_text()).get("name", directory.name) if (directory / "sweep.json").exists() \
        else directory.name
    body = f"""<p class="summary">{len(rows)} configurations, {len(trials)} trials.</p>
<h2>Configurations</h2><div id="ct-configurations">{_table(rows, header)}</div>
<h2>Box plots</h2><div class="figures">{figures}</div>
<h2>Trials</h2><div id="ct-trials">{_table(trials, keep)}</div>"""
    target = Path(out) if out is not None else directory / "report.html"
    return _write(target, _page(f"curvetrack sweep: {name}", body))


def report(directory: Path, out: Optional[Path] = None) -> Path:
    """The report of a run or a sweep directory, whichever it is."""
    directory = Path(directory)
    if not directory.is_dir():
        raise ReportError(f"{directory}: not a directory")
    if (directory / "metrics.json").exists():
        return run_report(directory, out)
    return sweep_report(directory, out)


def _write(target: Path, text: str) -> Path:
    target.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(target) as temporary:
        Path(temporary).write_text(text, encoding="utf-8")
    return target


_STYLE = """body{font:14px/1.4 system-ui,sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
h1{font-size:1.4em}h2{font-size:1.15em;margin-top:1.6em}canvas{border:1px solid #ccc;background:#fff;cursor:crosshair}
.controls{display:flex;gap:.8em;align-items:center;flex-wrap:wrap;margin:.4em 0}#ct-slider{flex:1;min-width:200px}
#ct-player{position:relative}#ct-tip{position:absolute;background:#fffbe6;border:1px solid #bba;padding:.3em .5em;
font-size:12px;pointer-events:none;white-space:pre}table{border-collapse:collapse;font-size:12px}
td,th{border:1px solid #ddd;padding:2px 6px;text-align:left}.figures{display:flex;flex-wrap:wrap;gap:1em}
figure{margin:0}img{max-width:520px}pre.scenario{background:#f6f6f6;padding:.6em;max-height:400px;overflow:auto}
.hint{color:#666;font-size:12px}#ct-errors{color:#b00}"""

_PLAYER = r"""
(function () {
  var D = CT_DATA, canvas = document.getElementById("ct-canvas"), ctx = canvas.getContext("2d");
  var slider = document.getElementById("ct-slider"), label = document.getElementById("ct-time");
  var play = document.getElementById("ct-play"), speed = document.getElementById("ct-speed");
  var links = document.getElementById("ct-links"), colour = document.getElementById("ct-colour");
  var tip = document.getElementById("ct-tip"), state = document.createElement("pre");
  state.id = "ct-state"; state.hidden = true; document.body.appendChild(state);
  var n = D.position.length ? D.position[0].length : 0, frame = 0, playing = false, last = null, az = -0.6, el = 0.5;
  var lo = D.bounds[0], hi = D.bounds[1], drawnAt = [], first = null;
  var contact = {}; D.collisions.forEach(function (p) { var k = p[0] + "-" + p[1];
    contact[k] = (D.first_contact[k] !== undefined) ? D.first_contact[k] : 0; });
  function project(p) {
    if (D.dim === 2) { var s = Math.min((canvas.width - 20) / (hi[0] - lo[0]), (canvas.height - 20) / (hi[1] - lo[1]));
      var ox = (canvas.width - s * (hi[0] - lo[0])) / 2, oy = (canvas.height - s * (hi[1] - lo[1])) / 2;
      return [ox + (p[0] - lo[0]) * s, canvas.height - oy - (p[1] - lo[1]) * s, s]; }
    var c = [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2];
    var x = p[0] - c[0], y = p[1] - c[1], z = p[2] - c[2];
    var x1 = x * Math.cos(az) - y * Math.sin(az), y1 = x * Math.sin(az) + y * Math.cos(az);
    var y2 = y1 * Math.cos(el) - z * Math.sin(el), z2 = y1 * Math.sin(el) + z * Math.cos(el);
    var span = Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]), s = Math.min(canvas.width, canvas.height) / (1.3 * span);
    return [canvas.width / 2 + x1 * s, canvas.height / 2 - z2 * s, s];
  }
  function hue(i, k) {
    var mode = colour.value;
    if (mode === "theta" && D.theta) { var v = D.theta[k][i][1]; return "hsl(" + (240 - 240 * Math.min(1, Math.abs(v))) + ",70%,45%)"; }
    if (mode === "distance" && D.distance) { var d = D.distance[k][i]; if (d === null) return "#999";
      return "hsl(" + (120 - 120 * Math.min(1, d / 1.5)) + ",70%,42%)"; }
    return "hsl(" + (360 * i / Math.max(1, n)) + ",65%,45%)";
  }
  function curveIndex(t) { var best = 0; for (var c = 0; c < D.curve_times.length; c++)
    if (Math.abs(D.curve_times[c] - t) < Math.abs(D.curve_times[best] - t)) best = c; return best; }
  function near(a, b) { var s = 0; for (var c = 0; c < D.dim; c++) s += (a[c] - b[c]) * (a[c] - b[c]); return Math.sqrt(s); }
  function draw() {
    var k = frame, t = D.t[k], P = D.position[k];
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (D.curves.length) { ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
      D.curves[curveIndex(t)].forEach(function (line) { ctx.beginPath();
        line.forEach(function (p, j) { var q = project(p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
        ctx.stroke(); }); }
    if (links.checked && D.range > 0) { ctx.strokeStyle = "rgba(60,90,200,0.35)"; ctx.lineWidth = 1;
      for (var i = 0; i < n; i++) for (var j = i + 1; j < n; j++) if (P[i][0] !== null && P[j][0] !== null && near(P[i], P[j]) <= D.range) {
        var a = project(P[i]), b = project(P[j]); ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke(); } }
    drawnAt = [];
    for (var i = 0; i < n; i++) {
      ctx.strokeStyle = hue(i, k); ctx.globalAlpha = 0.45; ctx.beginPath();
      for (var h = Math.max(0, k - 20), j = 0; h <= k; h++, j++) { var p = D.position[h][i]; if (p[0] === null) continue;
        var q = project(p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); }
      ctx.stroke(); ctx.globalAlpha = 1;
      if (P[i][0] === null) { drawnAt.push(null); continue; }
      var q = project(P[i]); drawnAt.push(q);
      ctx.fillStyle = hue(i, k); ctx.beginPath(); ctx.arc(q[0], q[1], Math.max(3, D.radius * q[2]), 0, 2 * Math.PI);
      ctx.globalAlpha = 0.75; ctx.fill(); ctx.globalAlpha = 1; }
    ctx.strokeStyle = "#d00"; ctx.lineWidth = 2.5;
    Object.keys(contact).forEach(function (key) {  // in contact now, or within a second of the first contact
      var ij = key.split("-"), a = drawnAt[+ij[0]], b = drawnAt[+ij[1]]; if (!a || !b) return;
      var since = t - contact[key], touching = near(P[+ij[0]], P[+ij[1]]) < 2 * D.radius;
      if (!touching && !(since >= -1e-9 && since < 1.0)) return;
      ctx.beginPath(); ctx.arc((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, Math.max(8, D.radius * a[2] * 1.4), 0, 2 * Math.PI); ctx.stroke(); });
    ctx.fillStyle = "#000"; ctx.font = "14px sans-serif";
    ctx.fillText("t = " + t.toFixed(2) + " s" + (D.W ? "   W = " + Number(D.W[k]).toPrecision(4) : ""), 12, 20);
    label.textContent = "t = " + t.toFixed(2) + " s";
    state.textContent = JSON.stringify({frame: k, t: t, robots: n, position: P, drawn: drawnAt.length,
                                        firstFrameMs: first});
    document.body.dataset.frame = String(k);
  }
  function go(k) { frame = Math.max(0, Math.min(D.t.length - 1, k)); slider.value = String(frame); draw(); }
  slider.addEventListener("input", function () { go(parseInt(slider.value, 10)); });
  [links, colour].forEach(function (c) { c.addEventListener("change", draw); });
  play.addEventListener("click", function () { playing = !playing; play.textContent = playing ? "Pause" : "Play";
    if (playing && frame >= D.t.length - 1) go(0); last = null; if (playing) requestAnimationFrame(tick); });
  function tick(now) { if (!playing) return;
    if (last !== null) { var target = D.t[frame] + (now - last) / 1000 * parseFloat(speed.value), k = frame;
      while (k < D.t.length - 1 && D.t[k + 1] <= target) k++; if (k === frame && k < D.t.length - 1 && D.t[k + 1] <= target) k++;
      if (k !== frame) { go(k); last = now; } } else last = now;
    if (frame >= D.t.length - 1) { playing = false; play.textContent = "Play"; return; }
    requestAnimationFrame(tick); }
  var dragging = null;
  canvas.addEventListener("mousedown", function (e) { dragging = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", function () { dragging = null; });
  canvas.addEventListener("mousemove", function (e) {
    var r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
    if (dragging && D.dim === 3) { az += (e.clientX - dragging[0]) * 0.01; el += (e.clientY - dragging[1]) * 0.01;
      dragging = [e.clientX, e.clientY]; draw(); return; }
    var best = -1, bd = 1e9; drawnAt.forEach(function (q, i) { if (!q) return; var d = Math.hypot(q[0] - x, q[1] - y);
      if (d < bd) { bd = d; best = i; } });
    if (best < 0 || bd > Math.max(10, D.radius * drawnAt[best][2])) { tip.hidden = true; return; }
    var P = D.position[frame], nb = [];
    for (var j = 0; j < n; j++) if (j !== best && P[j][0] !== null && near(P[best], P[j]) <= D.range) nb.push(j);
    var text = "robot " + best + "\nposition " + P[best].map(function (v) { return v.toFixed(2); }).join(", ");
    if (D.theta) text += "\ntheta " + D.theta[frame][best].map(function (v) { return v.toFixed(3); }).join(", ");
    if (D.range > 0) text += "\nneighbours " + (nb.length ? nb.join(", ") : "none");
    if (D.distance && D.distance[frame][best] !== null) text += "\ndistance to the curve " + D.distance[frame][best].toFixed(3) + " m";
    tip.textContent = text; tip.hidden = false; tip.style.left = (x + 14) + "px"; tip.style.top = (y + 14) + "px"; });
  canvas.addEventListener("mouseleave", function () { tip.hidden = true; });
  go(0); first = Math.round(performance.now()); draw();
  var m = location.hash.match(/frame=(\d+)/);  // #frame=K: the slider moved to K, as a user would
  if (m) { slider.value = m[1]; slider.dispatchEvent(new Event("input")); }
})();
"""
