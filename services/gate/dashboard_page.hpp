// The dashboard's one web page (GET /): self-contained (inline CSS and JS, no external URL: the
// machines it runs on have no internet), polling /api/state every second (incrementally, with
// ?since=<last k>) and drawing on <canvas> with the small chart code below:
//   * S_k against k with tau_sup, Delta_scale against k with tau_scale (the hold period K_h
//     shaded; points that fail their test drawn red);
//   * the hold / sync / accept / reject history as a colour strip, one column per update;
//   * service health (alive, state, update, rate, last heard) and the topics the gate reads;
//   * map statistics and the preview /map.png, hidden while the map has none.
// After each drawing the page sets attributes on <body> for tests and scripts: data-updates (the
// decisions drawn), data-last-k, data-services, data-alive, data-map (1 with a map summary),
// data-polls and data-error (the last failed poll, empty when fine).
#pragma once

namespace colon3r::service {

inline constexpr const char kDashboardPage[] = R"HTML(<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>Colon3R gate dashboard</title>
<style>
  body { font: 14px/1.35 system-ui, sans-serif; margin: 0; background: #f5f6f8; color: #1d2330; }
  header { background: #1d2330; color: #fff; padding: 10px 18px; display: flex; gap: 24px;
           align-items: baseline; flex-wrap: wrap; }
  header h1 { font-size: 18px; margin: 0; }
  header .kv { opacity: .85; }
  main { display: grid; grid-template-columns: 2fr 1fr; gap: 14px; padding: 14px; }
  section { background: #fff; border-radius: 6px; box-shadow: 0 1px 3px rgba(0,0,0,.12);
            padding: 10px 12px; }
  h2 { font-size: 14px; margin: 0 0 6px; color: #3a4458; }
  canvas { width: 100%; display: block; }
  table { border-collapse: collapse; width: 100%; font-size: 13px; }
  th, td { text-align: left; padding: 3px 6px; border-bottom: 1px solid #e4e7ec; }
  td.num { text-align: right; font-variant-numeric: tabular-nums; }
  .up { color: #17813a; font-weight: 600; } .down { color: #c0392b; font-weight: 600; }
  .legend span { display: inline-block; margin-right: 12px; }
  .sw { display: inline-block; width: 10px; height: 10px; margin-right: 4px; vertical-align: -1px; }
  #error { color: #c0392b; }
  #mapimg { max-width: 100%; border: 1px solid #e4e7ec; margin-top: 8px; }
  .wide { grid-column: 1 / span 2; }
</style>
</head>
<body data-updates="0" data-polls="0" data-error="">
<header>
  <h1>Colon3R gate</h1>
  <span class="kv" id="run">run -</span>
  <span class="kv" id="counts">-</span>
  <span class="kv" id="version">-</span>
  <span id="error"></span>
</header>
<main>
  <div>
    <section><h2>S<sub>k</sub> (mean reliability) and &tau;<sub>sup</sub></h2>
      <canvas id="sk" height="220"></canvas></section>
    <section style="margin-top:14px"><h2>&Delta;<sub>scale</sub> (scale drift) and &tau;<sub>scale</sub></h2>
      <canvas id="ds" height="220"></canvas></section>
    <section style="margin-top:14px"><h2>Decisions</h2>
      <canvas id="strip" height="46"></canvas>
      <div class="legend" id="legend"></div></section>
  </div>
  <div>
    <section><h2>Services</h2>
      <table><thead><tr><th>service</th><th>alive</th><th>state</th><th>update</th>
        <th>upd/s</th><th>heard</th></tr></thead><tbody id="services"></tbody></table></section>
    <section style="margin-top:14px"><h2>Topics read by the gate</h2>
      <table><thead><tr><th>topic</th><th>received</th><th>msg/s</th></tr></thead>
        <tbody id="topics"></tbody></table></section>
    <section style="margin-top:14px"><h2>Map</h2>
      <table><tbody id="map"><tr><td>no MapSummary yet</td></tr></tbody></table>
      <img id="mapimg" alt="map preview" hidden></section>
  </div>
</main>
<script>
"use strict";
const COLORS = { hold: "#9aa3b2", sync: "#2f6fdb", accept: "#1f9d4c", reject: "#d64235" };
let history = [], lastK = 0, polls = 0, state = null, mapStamp = 0;

function setupCanvas(c) {
  const dpr = window.devicePixelRatio || 1, w = c.clientWidth || 600, h = c.height / (c._dpr || 1);
  c._dpr = dpr; c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
  const g = c.getContext("2d"); g.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { g: g, w: w, h: h };
}

function ticks(lo, hi, n) {
  const step0 = (hi - lo) / n, mag = Math.pow(10, Math.floor(Math.log10(step0 || 1)));
  const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= step0) || step0;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-12; v += step) out.push(+v.toPrecision(6));
  return out;
}

// Line chart of history[key] against k with a threshold line; `bad(v, thr)` marks failing points.
function drawSeries(id, key, thr, bad, color, holdK) {
  const { g, w, h } = setupCanvas(document.getElementById(id));
  const L = 52, R = 10, T = 8, B = 24, pw = w - L - R, ph = h - T - B;
  g.clearRect(0, 0, w, h);
  const pts = history.filter(u => u[key] !== null && isFinite(u[key]));
  const k0 = history.length ? history[0].k : 0, k1 = history.length ? history[history.length - 1].k : 1;
  let lo = Math.min(0, thr), hi = thr;
  for (const u of pts) { lo = Math.min(lo, u[key]); hi = Math.max(hi, u[key]); }
  if (hi <= lo) hi = lo + 1;
  hi += (hi - lo) * 0.08;
  const X = k => L + (k1 > k0 ? (k - k0) / (k1 - k0) : 0.5) * pw, Y = v => T + (1 - (v - lo) / (hi - lo)) * ph;
  if (holdK > 0 && k0 < holdK) {
    g.fillStyle = "rgba(154,163,178,.15)";
    g.fillRect(X(k0), T, Math.min(X(holdK), L + pw) - X(k0), ph);
  }
  g.strokeStyle = "#e4e7ec"; g.fillStyle = "#5b6475"; g.font = "11px system-ui"; g.lineWidth = 1;
  for (const v of ticks(lo, hi, 4)) {
    g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(L + pw, Y(v)); g.stroke();
    g.textAlign = "right"; g.fillText(String(v), L - 4, Y(v) + 4);
  }
  g.textAlign = "center";
  for (const k of ticks(k0, k1, 6)) if (Number.isInteger(k)) g.fillText(String(k), X(k), h - 6);
  g.strokeStyle = "#c0392b"; g.setLineDash([6, 4]); g.beginPath();
  g.moveTo(L, Y(thr)); g.lineTo(L + pw, Y(thr)); g.stroke(); g.setLineDash([]);
  g.textAlign = "left"; g.fillStyle = "#c0392b"; g.fillText("threshold " + thr, L + 4, Y(thr) - 4);
  g.strokeStyle = color; g.lineWidth = 1.6; g.beginPath();
  let pen = false;
  for (const u of history) {
    const v = u[key];
    if (v === null || !isFinite(v)) { pen = false; continue; }
    if (pen) g.lineTo(X(u.k), Y(v)); else g.moveTo(X(u.k), Y(v));
    pen = true;
  }
  g.stroke();
  if (pts.length <= 400) for (const u of pts) {
    g.fillStyle = bad(u[key], thr) ? "#d64235" : color;
    g.beginPath(); g.arc(X(u.k), Y(u[key]), 2.4, 0, 6.3); g.fill();
  }
  return pts.length;
}

function drawStrip() {
  const { g, w, h } = setupCanvas(document.getElementById("strip"));
  g.clearRect(0, 0, w, h);
  const n = history.length;
  if (!n) return 0;
  const cw = w / n;
  history.forEach((u, i) => {
    g.fillStyle = COLORS[u.action] || "#000";
    g.fillRect(i * cw, 0, Math.max(cw, 1), h - 14);
  });
  g.fillStyle = "#5b6475"; g.font = "11px system-ui"; g.textAlign = "left";
  g.fillText("k " + history[0].k, 2, h - 2);
  g.textAlign = "right"; g.fillText("k " + history[n - 1].k, w - 2, h - 2);
  return n;
}

function cell(text, cls) {
  const td = document.createElement("td");
  td.textContent = text;
  if (cls) td.className = cls;
  return td;
}

function fillRows(id, rows) {
  const body = document.getElementById(id);
  body.replaceChildren(...rows.map(cells => {
    const tr = document.createElement("tr"); cells.forEach(c => tr.appendChild(c)); return tr;
  }));
}

const fmt = (v, d) => (v === null || v === undefined || !isFinite(v)) ? "-" : Number(v).toFixed(d);

function drawTables(s) {
  fillRows("services", s.services.map(v => [cell(v.name), cell(v.alive ? "up" : "down", v.alive ? "up" : "down"),
    cell(v.state), cell(String(v.update), "num"), cell(fmt(v.update_rate, 2), "num"),
    cell(v.last_seen_s === null ? "never" : fmt(v.last_seen_s, 1) + " s ago", "num")]));
  fillRows("topics", s.topics.map(t => [cell(t.topic), cell(String(t.received), "num"), cell(fmt(t.rate, 2), "num")]));
  const m = s.map, img = document.getElementById("mapimg");
  if (m) {
    const ext = i => fmt(m.extent_max_cm[i] - m.extent_min_cm[i], 1);
    fillRows("map", [["points", m.points], ["frames", m.frames], ["windows", m.windows],
      ["fragments", m.fragments], ["extent (cm)", ext(0) + " x " + ext(1) + " x " + ext(2)],
      ["drift (cm)", fmt(m.drift_cm, 3)], ["dropped frames", m.dropped_frames],
      ["latency (ms)", fmt(m.latency_ms, 1)], ["teacher version", m.teacher_version],
      ["age", fmt(m.age_s, 1) + " s"]].map(r => [cell(r[0]), cell(String(r[1]), "num")]));
  }
  if (s.map_png) {
    if (Date.now() - mapStamp > 5000) { mapStamp = Date.now(); img.src = "/map.png?t=" + mapStamp; }
    img.hidden = false;
  } else {
    img.hidden = true;
  }
}

function draw(s) {
  const t = s.thresholds, gate = s.gate, a = gate.actions;
  document.getElementById("run").textContent = "run " + s.run_id + " \u00b7 " + s.mode + " \u00b7 " + s.pipeline_mode;
  document.getElementById("counts").textContent = "k " + gate.update + " \u00b7 hold " + a.hold + " sync " + a.sync +
    " accept " + a.accept + " reject " + a.reject;
  document.getElementById("version").textContent = "teacher v" + gate.teacher_version +
    (gate.staleness === null ? "" : " \u00b7 staleness " + gate.staleness);
  const nSk = drawSeries("sk", "s_k", t.tau_sup, (v, thr) => v < thr, "#2f6fdb", t.hold_updates);
  const nDs = drawSeries("ds", "delta_scale", t.tau_scale, (v, thr) => v > thr, "#8e44ad", t.hold_updates);
  const n = drawStrip();
  document.getElementById("legend").innerHTML = Object.keys(COLORS).map(k =>
    '<span><i class="sw" style="background:' + COLORS[k] + '"></i>' + k + " " + a[k] + "</span>").join("");
  drawTables(s);
  const b = document.body.dataset;
  b.updates = String(n); b.lastK = String(lastK); b.skPoints = String(nSk); b.dsPoints = String(nDs);
  b.services = String(s.services.length); b.alive = String(s.services.filter(v => v.alive).length);
  b.map = s.map ? "1" : "0";
}

async function poll() {
  try {
    const r = await fetch("/api/state?since=" + lastK, { cache: "no-store" });
    if (!r.ok) throw new Error("/api/state: HTTP " + r.status);
    const s = await r.json();
    if (s.gate.update < lastK) { history = []; lastK = 0; return poll(); }  // a new run
    history = history.concat(s.history);
    if (history.length > s.history_limit) history = history.slice(history.length - s.history_limit);
    if (history.length) lastK = history[history.length - 1].k;
    state = s;
    draw(s);
    document.getElementById("error").textContent = "";
    document.body.dataset.error = "";
  } catch (e) {
    document.getElementById("error").textContent = String(e);
    document.body.dataset.error = String(e);
  }
  document.body.dataset.polls = String(++polls);
}

window.addEventListener("resize", () => { if (state) draw(state); });
(function loop() { poll().finally(() => setTimeout(loop, 1000)); })();
</script>
</body>
</html>
)HTML";

}  // namespace colon3r::service
