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
  function niceStep(span) { var raw = span / 6, mag = Math.pow(10, Math.floor(Math.log10(raw))), r = raw / mag;
    return mag * (r < 1.5 ? 1 : r < 3.5 ? 2 : r < 7.5 ? 5 : 10); }
  function drawAxes() {  // 2-D: a grid at round metres, labelled; 3-D: the x, y, z directions
    ctx.save(); ctx.font = "11px sans-serif"; ctx.fillStyle = "#666"; ctx.strokeStyle = "#e4e4e4"; ctx.lineWidth = 1;
    if (D.dim === 2) {
      var step = niceStep(Math.max(hi[0] - lo[0], hi[1] - lo[1])), v, a, b;
      for (v = Math.ceil(lo[0] / step) * step; v <= hi[0]; v += step) { a = project([v, lo[1]]); b = project([v, hi[1]]);
        ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke(); ctx.fillText(String(+v.toFixed(3)), a[0] + 2, a[1] - 3); }
      for (v = Math.ceil(lo[1] / step) * step; v <= hi[1]; v += step) { a = project([lo[0], v]); b = project([hi[0], v]);
        ctx.beginPath(); ctx.moveTo(a[0], a[1]); ctx.lineTo(b[0], b[1]); ctx.stroke(); ctx.fillText(String(+v.toFixed(3)), a[0] + 2, a[1] - 3); }
      var right = project([hi[0], lo[1]]), top = project([lo[0], hi[1]]), xl = "x [m] →"; ctx.fillStyle = "#333";
      ctx.fillText(xl, right[0] - ctx.measureText(xl).width - 4, right[1] - 16);  // clear of the tick labels
      ctx.fillText("y [m] ↑", top[0] + 24, top[1] + 40);  // below the time and W line
    } else {
      var o = [lo[0], lo[1], lo[2]], len = niceStep(Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2])) * 2;
      ["x", "y", "z"].forEach(function (name, c) { var e = o.slice(); e[c] += len; var p = project(o), q = project(e);
        ctx.strokeStyle = "#888"; ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
        ctx.fillStyle = "#333"; ctx.fillText(name, q[0] + 3, q[1] - 3); });
      var p0 = project(o); ctx.fillText("axes " + (+len.toFixed(3)) + " m", p0[0] + 4, p0[1] + 14);
    }
    ctx.restore();
  }
  function drawLegend() {  // what the colours mean, top right
    var mode = colour.value, w = 150, x = canvas.width - w - 12, y = 10, text, top;
    ctx.save(); ctx.font = "11px sans-serif"; ctx.fillStyle = "rgba(255,255,255,0.85)"; ctx.fillRect(x - 6, y - 2, w + 12, 42);
    ctx.fillStyle = "#333";
    if (mode === "id" || (mode === "distance" && !D.distance) || (mode === "theta" && !D.theta)) {
      ctx.fillText("colour: robot id", x, y + 12); ctx.restore(); return; }
    var grad = ctx.createLinearGradient(x, 0, x + w, 0);
    for (var k = 0; k <= 4; k++) { var h = mode === "theta" ? 240 - 240 * k / 4 : 120 - 120 * k / 4;
      grad.addColorStop(k / 4, "hsl(" + h + ",70%," + (mode === "theta" ? 45 : 42) + "%)"); }
    text = mode === "theta" ? "|θ₂| (circulation)" : (D.dim === 2 ? "distance to the curve [m]" : "|α| (off the curve)");
    top = mode === "theta" ? "≥ 1" : "≥ 1.5";
    ctx.fillText(text, x, y + 10); ctx.fillStyle = grad; ctx.fillRect(x, y + 15, w, 9);
    ctx.fillStyle = "#333"; ctx.fillText("0", x, y + 36); ctx.fillText(top, x + w - ctx.measureText(top).width, y + 36);
    ctx.restore();
  }
  function curveIndex(t) { var best = 0; for (var c = 0; c < D.curve_times.length; c++)
    if (Math.abs(D.curve_times[c] - t) < Math.abs(D.curve_times[best] - t)) best = c; return best; }
  function near(a, b) { var s = 0; for (var c = 0; c < D.dim; c++) s += (a[c] - b[c]) * (a[c] - b[c]); return Math.sqrt(s); }
  function draw() {
    var k = frame, t = D.t[k], P = D.position[k];
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    drawAxes();
    if (D.curves.length) { ctx.strokeStyle = "#000"; ctx.lineWidth = 1.5;
      D.curves[curveIndex(t)].forEach(function (line) { ctx.beginPath();
        line.forEach(function (p, j) { var q = project(p); if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
        ctx.stroke(); }); }
    var centres = [];
    (D.obstacles || []).forEach(function (o, m) {  // the obstacles where they are at this frame
      var c = D.obstacle_centres[k][m]; centres.push(c);
      ctx.strokeStyle = "#444"; ctx.fillStyle = "rgba(90,90,90,0.45)"; ctx.lineWidth = 1.2;
      o.lines.forEach(function (line) { ctx.beginPath();
        line.forEach(function (p, j) { var w = p.map(function (v, a) { return v + c[a]; }), q = project(w);
          if (j) ctx.lineTo(q[0], q[1]); else ctx.moveTo(q[0], q[1]); });
        if (D.dim === 2) ctx.fill(); ctx.stroke(); });
      var mid = project(c); ctx.fillStyle = "#222"; ctx.font = "10px sans-serif";
      ctx.fillText(o.name, mid[0] - ctx.measureText(o.name).width / 2, mid[1] + 3); });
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
      ctx.globalAlpha = 0.75; ctx.fill(); ctx.globalAlpha = 1;
      if (D.heading && D.heading[k][i] !== null) {  // a unicycle: the way it faces
        var a = D.heading[k][i], tip = project([P[i][0] + 1.2 * D.radius * Math.cos(a), P[i][1] + 1.2 * D.radius * Math.sin(a)]);
        ctx.strokeStyle = "#111"; ctx.lineWidth = 2; ctx.beginPath(); ctx.moveTo(q[0], q[1]); ctx.lineTo(tip[0], tip[1]);
        ctx.stroke(); } }
    ctx.strokeStyle = "#d00"; ctx.lineWidth = 2.5;
    Object.keys(contact).forEach(function (key) {  // in contact now, or within a second of the first contact
      var ij = key.split("-"), a = drawnAt[+ij[0]], b = drawnAt[+ij[1]]; if (!a || !b) return;
      var since = t - contact[key], touching = near(P[+ij[0]], P[+ij[1]]) < 2 * D.radius;
      if (!touching && !(since >= -1e-9 && since < 1.0)) return;
      ctx.beginPath(); ctx.arc((a[0] + b[0]) / 2, (a[1] + b[1]) / 2, Math.max(8, D.radius * a[2] * 1.4), 0, 2 * Math.PI); ctx.stroke(); });
    Object.keys(D.obstacle_contacts || {}).forEach(function (key) {  // a robot within a second of touching an obstacle
      var robot = +key.split("-")[0], a = drawnAt[robot], since = t - D.obstacle_contacts[key];
      if (!a || !(since >= -1e-9 && since < 1.0)) return;
      ctx.strokeStyle = "#d00"; ctx.lineWidth = 2.5; ctx.beginPath();
      ctx.arc(a[0], a[1], Math.max(8, D.radius * a[2] * 1.4), 0, 2 * Math.PI); ctx.stroke(); });
    drawLegend();
    ctx.fillStyle = "#000"; ctx.font = "14px sans-serif";
    ctx.fillText("t = " + t.toFixed(2) + " s" + (D.W ? "   W = " + Number(D.W[k]).toPrecision(4) : ""), 12, 20);
    label.textContent = "t = " + t.toFixed(2) + " s";
    state.textContent = JSON.stringify({frame: k, t: t, robots: n, position: P, drawn: drawnAt.length,
                                        firstFrameMs: first, obstacles: centres, heading: D.heading ? D.heading[k] : null});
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
