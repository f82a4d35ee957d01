"""The offline replay page: one self-contained HTML file that plays a trace back tick by tick.

The page carries its own CSS and JavaScript and the trace data (JSON in a
``<script type="application/json">``); it loads nothing (its
Content-Security-Policy forbids any fetch), so it works from a file, offline.
It shows

- the tree, each node coloured by its status at the selected tick (ticked
  nodes outlined), with guards, timeouts, retries and skill parameters;
- a time slider, play/pause with a speed, step buttons and keys (space, arrows);
- plots of the measured force and moment (tool axes) and of the averaged
  contact force against the force limit, with a cursor at the selected tick
  (click a plot to go there);
- top, side and end views of plate and receptacle at that tick: the true
  plate (simulation) and the believed one, the estimated contact point and
  the contact force vector (the thesis' force-updated operator display).

The contact point is the perception's estimate when the trace has one
(blackboard ``contact``); otherwise the point where the line of action of
the averaged wrench enters the plate (a single-contact reading of the
wrench, labelled as such). A broken trace shows a banner with the line where
it breaks and plays the ticks before it.
"""

from __future__ import annotations

import html
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from .trace import Trace, pose_vec, read_trace, tick_pose

__all__ = ["replay_data", "replay_html", "write_replay", "line_of_action_contact"]

MIN_CONTACT_N = 8.0  # below this averaged force the line of action is noise: no contact point drawn


def _r(x: Any, nd: int) -> float | None:
    if x is None:
        return None
    x = float(x)
    if not math.isfinite(x):
        return None
    v = round(x, nd)
    return 0.0 if v == 0 else v


def _boxes(geometry: dict[str, Any], which: str) -> list[tuple[np.ndarray, np.ndarray, str]]:
    out = []
    for b in geometry[which]["boxes"]:
        c = np.asarray(b["xyz"], dtype=float)
        h = np.asarray(b["size"], dtype=float) / 2
        out.append((c - h, c + h, str(b["name"])))
    return out


def line_of_action_contact(wrench_tool: Any, geometry: dict[str, Any]) -> tuple[np.ndarray, np.ndarray] | None:
    """Point (plate frame) and force (plate axes) of a single contact explaining ``wrench_tool``.

    The averaged wrench is taken about the tool origin in tool axes (plate
    axes are parallel). Its line of action ``r = F x M / |F|^2 + a F`` is
    followed along the force; the point where it first enters one of the
    plate's boxes (handle excluded) is where a single contact pushing with
    ``F`` would be. None below :data:`MIN_CONTACT_N` or when the line misses the plate.
    """
    w = np.asarray(wrench_tool, dtype=float)
    if w.shape != (6,) or not np.all(np.isfinite(w)):
        return None
    F, M = w[:3], w[3:]
    n2 = float(F @ F)
    if n2 < MIN_CONTACT_N ** 2:
        return None
    origin = np.asarray(geometry["plate"]["tool_origin_in_plate"], dtype=float)
    q = np.cross(F, M) / n2 + origin
    d = F / math.sqrt(n2)
    best: float | None = None
    for lo, hi, name in _boxes(geometry, "plate"):
        if name == "handle":
            continue
        t0, t1 = -math.inf, math.inf
        for ax in range(3):
            if abs(d[ax]) < 1e-12:
                if q[ax] < lo[ax] or q[ax] > hi[ax]:
                    t0, t1 = 1.0, 0.0
                    break
                continue
            a, b = (lo[ax] - q[ax]) / d[ax], (hi[ax] - q[ax]) / d[ax]
            t0, t1 = max(t0, min(a, b)), min(t1, max(a, b))
        if t0 <= t1 and (best is None or t0 < best):
            best = t0
    if best is None:
        return None
    return q + best * d, F


def _changes(values: list[Any]) -> list[list[Any]]:
    """``[[index, value], ...]`` where the value changes (the page looks the value up by index)."""
    out: list[list[Any]] = []
    last: Any = object()
    for i, v in enumerate(values):
        if v != last:
            out.append([i, v])
            last = v
    return out


def replay_data(trace: Trace) -> dict[str, Any]:
    """Everything the page draws, as JSON-able data (columns per tick)."""
    h = trace.header
    geometry = h.get("geometry")
    params = h.get("params") or {}
    ticks = trace.ticks
    n = len(ticks)
    plate_in_tool = np.eye(4)
    if geometry:
        plate_in_tool[:3, 3] = -np.asarray(geometry["plate"]["tool_origin_in_plate"], dtype=float)
    t = [_r(x["t"], 4) for x in ticks]
    w = [[_r((x.get("w") or [None] * 6)[j], 3) for x in ticks] for j in range(6)]
    f = [_r(x.get("f"), 2) for x in ticks]
    truth: list[float | None] = []
    believed: list[float | None] = []
    cp: list[float | None] = []
    cf: list[float | None] = []
    csrc: list[str | None] = []
    ckind: list[str | None] = []
    for x in ticks:
        X = tick_pose(x, "x", "xr")
        truth.extend([None] * 6 if X is None else [_r(v, 6) for v in pose_vec(X)])
        tool = tick_pose(x, "tp", "tr")
        B = tick_pose(x, "b")
        if tool is not None and B is not None:
            P = np.linalg.inv(B) @ tool @ plate_in_tool
            believed.extend(_r(v, 6) for v in pose_vec(P))
        else:
            believed.extend([None] * 6)
        c = x.get("c")
        point = force = None
        src = kind = None
        if isinstance(c, dict) and c.get("p") is not None:
            point, force, src, kind = c.get("p"), c.get("F"), "perception estimate", c.get("kind")
        elif isinstance(c, dict):
            src, kind = "perception estimate", c.get("kind")
        elif geometry and x.get("wa") is not None:
            got = line_of_action_contact(x["wa"], geometry)
            if got is not None:
                point, force = got[0].tolist(), got[1].tolist()
                src, kind = "line of action of the averaged wrench", "single contact assumed"
        cp.extend([None] * 3 if point is None else [_r(v, 5) for v in point])
        cf.extend([None] * 3 if force is None else [_r(v, 2) for v in force])
        csrc.append(src)
        ckind.append(kind)
    meta = dict(h.get("meta") or {})
    end = trace.end
    outcome = (end or {}).get("outcome")
    return {
        "title": f"{h['tree'].get('name', 'tree')} replay",
        "tree": h["tree"].get("name"),
        "created": h.get("created"),
        "meta": meta,
        "outcome": outcome,
        "end": end,
        "error": None if trace.error is None else trace.error.message,
        "error_line": None if trace.error is None else trace.error.line,
        "nodes": trace.nodes,
        "n": n,
        "t": t,
        "w": w,
        "f": f,
        "limit_n": params.get("force_limit_n"),
        "touch_n": params.get("touch_force_n"),
        "min_contact_n": MIN_CONTACT_N,
        "status": _changes([x["status"] for x in ticks]),
        "visited": _changes([x.get("v") or [] for x in ticks]),
        "phase": _changes([x.get("ph") for x in ticks]),
        "fm": _changes([x.get("fm") for x in ticks]),
        "ok": _changes([x.get("ok") for x in ticks]),
        "truth": truth if any(v is not None for v in truth) else None,
        "believed": believed if any(v is not None for v in believed) else None,
        "cp": cp,
        "cf": cf,
        "csrc": _changes(csrc),
        "ckind": _changes(ckind),
        "geometry": geometry,
    }


def _json_for_script(obj: Any) -> str:
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False, ensure_ascii=True)
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def replay_html(trace: Trace) -> str:
    """The page for ``trace`` (a :class:`~.trace.Trace`, broken or whole)."""
    data = replay_data(trace)
    return (_TEMPLATE.replace("__TITLE__", html.escape(data["title"]))
            .replace("__DATA__", _json_for_script(data)))


def write_replay(trace_or_path: Trace | str | os.PathLike[str], out: str | os.PathLike[str]) -> tuple[Path, Trace]:
    """Write the page of a trace (or a trace file) to ``out``; the trace read is returned too."""
    trace = trace_or_path if isinstance(trace_or_path, Trace) else read_trace(trace_or_path)
    p = Path(out)
    p.write_text(replay_html(trace), encoding="utf-8")
    return p, trace


_TEMPLATE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="default-src 'none'; style-src 'unsafe-inline'; script-src 'unsafe-inline'; img-src data:">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>
:root { --run: #f2b705; --ok: #2e9e44; --fail: #d9342b; --idle: #c9c9c9; --ink: #1d1d1f; --mute: #666; }
* { box-sizing: border-box; }
body { margin: 0; font: 13px/1.35 system-ui, -apple-system, "Segoe UI", "DejaVu Sans", sans-serif; color: var(--ink);
       background: #f6f6f4; }
header { padding: 6px 12px 4px; background: #22303c; color: #fff; display: flex; gap: 16px; align-items: baseline;
         flex-wrap: wrap; }
header h1 { font-size: 16px; margin: 0; }
header .meta { color: #cfd8df; font-size: 12px; }
#banner { display: none; margin: 0; padding: 6px 12px; background: #fde2e0; color: #8a1510; border-bottom: 2px solid #d9342b;
          font-weight: 600; }
#banner.show { display: block; }
#errors { display: none; padding: 4px 12px; background: #fff3cd; color: #6b4e00; font-family: monospace; }
#controls { display: flex; gap: 8px; align-items: center; padding: 6px 12px; background: #fff; border-bottom: 1px solid #ddd; }
#controls button { font: inherit; padding: 2px 10px; border: 1px solid #aaa; border-radius: 4px; background: #f2f2f2;
                   cursor: pointer; min-width: 34px; }
#controls button:hover { background: #e6e6e6; }
#slider { flex: 1; }
#readout { font-variant-numeric: tabular-nums; min-width: 230px; }
main { display: grid; grid-template-columns: 350px minmax(360px, 1fr) minmax(420px, 1.1fr); gap: 8px; padding: 8px;
       height: calc(100vh - 92px); min-height: 640px; }
section { background: #fff; border: 1px solid #ddd; border-radius: 6px; padding: 6px 8px; overflow: hidden;
          display: flex; flex-direction: column; min-height: 0; }
h2 { font-size: 13px; margin: 0 0 4px; color: #333; }
#tree { overflow: auto; flex: 1; font-size: 12px; }
#tree ul { list-style: none; margin: 0; padding-left: 14px; border-left: 1px dotted #bbb; }
#tree > ul { padding-left: 0; border-left: none; }
#tree li { margin: 1px 0; }
.node { display: flex; gap: 5px; align-items: center; padding: 1px 4px; border-radius: 4px; border: 1.5px solid transparent;
        background: #f1f1f1; }
.node .dot { width: 10px; height: 10px; border-radius: 50%; background: var(--idle); flex: none; }
.node .kind { font-size: 10px; color: #555; border: 1px solid #bbb; border-radius: 3px; padding: 0 3px; flex: none; }
.node .name { white-space: nowrap; flex: none; }
.node .p, .sp { color: var(--mute); font-size: 10.5px; white-space: nowrap; overflow: hidden; text-overflow: ellipsis;
                min-width: 0; }
.sp { padding-left: 24px; }
.node.st-R { background: #fff4cc; } .node.st-R .dot { background: var(--run); }
.node.st-S { background: #dcf3df; } .node.st-S .dot { background: var(--ok); }
.node.st-F { background: #fbdcda; } .node.st-F .dot { background: var(--fail); }
.node.visited { border-color: #333; font-weight: 600; }
.kind-guard .kind { border-color: #b03030; color: #b03030; }
.kind-skill .kind { border-color: #2e7d32; color: #2e7d32; }
#legend { font-size: 11px; color: var(--mute); padding-top: 4px; border-top: 1px solid #eee; }
#legend span.sw { display: inline-block; width: 10px; height: 10px; border-radius: 50%; vertical-align: -1px; margin: 0 3px 0 8px; }
.plot { position: relative; flex: 1; min-height: 120px; }
.plot canvas { position: absolute; left: 0; top: 0; width: 100%; height: 100%; cursor: crosshair; }
.views { display: grid; grid-template-rows: 1.5fr 1fr 1fr auto; gap: 4px; flex: 1; min-height: 0; }
.view { position: relative; border: 1px solid #e4e4e4; border-radius: 4px; min-height: 90px; background: #fcfcfb; }
.view svg { position: absolute; left: 0; top: 0; width: 100%; height: 100%; }
.view .tools { position: absolute; right: 4px; top: 3px; display: flex; gap: 3px; font-size: 11px; z-index: 2; }
.view .tools button { font-size: 11px; padding: 0 5px; border: 1px solid #bbb; background: #fff; border-radius: 3px; cursor: pointer; }
.view .tools label { background: rgba(255,255,255,.85); padding: 0 3px; }
#info { font-size: 11.5px; font-variant-numeric: tabular-nums; display: grid; grid-template-columns: auto 1fr; gap: 0 10px; }
#info b { font-weight: 600; color: #444; }
</style>
</head>
<body data-replay="loading">
<header><h1 id="title">replay</h1><span class="meta" id="meta"></span></header>
<div id="banner" role="alert"></div>
<div id="errors"></div>
<div id="controls">
  <button id="play" title="play / pause (space)">&#9654;</button>
  <button id="back" title="one tick back (left arrow)">&#9664;&#9664;</button>
  <button id="fwd" title="one tick on (right arrow)">&#9654;&#9654;</button>
  <input id="slider" type="range" min="0" max="0" value="0" step="1" aria-label="tick">
  <span id="readout"></span>
  <label>speed <select id="speed"></select></label>
</div>
<main>
  <section><h2>Tree at this tick</h2><div id="tree"></div><div id="legend"></div></section>
  <section>
    <h2>Measured wrench (tool axes) and contact force</h2>
    <div class="plot"><canvas id="plotF"></canvas></div>
    <div class="plot"><canvas id="plotM"></canvas></div>
    <div class="plot"><canvas id="plotC"></canvas></div>
  </section>
  <section>
    <h2>Plate and receptacle (receptacle frame)</h2>
    <div class="views">
      <div class="view" id="vtop"></div>
      <div class="view" id="vside"></div>
      <div class="view" id="vend"></div>
      <div id="info"></div>
    </div>
  </section>
</main>
<script id="trace-data" type="application/json">__DATA__</script>
<script>
"use strict";
(function () {
  var errors = [];
  function report(msg) {
    errors.push(String(msg));
    var box = document.getElementById("errors");
    box.style.display = "block";
    box.textContent = "page error: " + errors.join(" | ");
    document.body.setAttribute("data-replay", "error");
  }
  window.addEventListener("error", function (e) { report(e.message || e); });

  var D;
  try { D = JSON.parse(document.getElementById("trace-data").textContent); }
  catch (e) { report("the embedded trace data cannot be read: " + e); return; }

  var N = D.n, T = D.t;
  var STATUS_NAME = { R: "running", S: "success", F: "failure", I: "not ticked / invalid" };
  var cur = 0, playing = false, speed = 1, lastFrame = null, simClock = 0;

  function $(id) { return document.getElementById(id); }
  function el(tag, attrs, text) {
    var e = document.createElement(tag);
    if (attrs) for (var k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined) e.textContent = text;
    return e;
  }
  var SVGNS = "http://www.w3.org/2000/svg";
  function sv(tag, attrs) {
    var e = document.createElementNS(SVGNS, tag);
    if (attrs) for (var k in attrs) e.setAttribute(k, attrs[k]);
    return e;
  }
  function fmt(v, nd) { return (v === null || v === undefined || !isFinite(v)) ? "\u2013" : Number(v).toFixed(nd); }
  function at(changes, i) {  // value of a [[index, value], ...] change list at tick i
    var lo = 0, hi = changes.length - 1, best = -1;
    while (lo <= hi) { var mid = (lo + hi) >> 1; if (changes[mid][0] <= i) { best = mid; lo = mid + 1; } else hi = mid - 1; }
    return best < 0 ? null : changes[best][1];
  }
  function tickAtTime(t) {
    var lo = 0, hi = N - 1;
    if (N === 0) return 0;
    if (t <= T[0]) return 0;
    if (t >= T[N - 1]) return N - 1;
    while (hi - lo > 1) { var mid = (lo + hi) >> 1; if (T[mid] <= t) lo = mid; else hi = mid; }
    return (t - T[lo] < T[hi] - t) ? lo : hi;
  }

  // ---------------------------------------------------------------- header, banner
  $("title").textContent = D.title;
  document.title = D.title;
  var m = D.meta || {}, bits = [];
  Object.keys(m).forEach(function (k) { var v = m[k]; if (v !== null && typeof v !== "object") bits.push(k + " " + v); });
  if (D.outcome) bits.push("outcome: " + (D.outcome.success ? "inserted" : ("failed (" + D.outcome.failure_mode + ")")) +
                           (D.outcome.detail ? ", " + D.outcome.detail : ""));
  bits.push(N + " ticks" + (N ? ", " + fmt(T[0], 2) + "\u2013" + fmt(T[N - 1], 2) + " s" : ""));
  $("meta").textContent = bits.join(" \u00b7 ");
  if (D.error) {
    var b = $("banner");
    b.textContent = "This trace is broken: " + D.error + ". The page shows the " + N + " tick" + (N === 1 ? "" : "s") +
                    " before the break.";
    b.className = "show";
  }

  // ---------------------------------------------------------------- tree
  var nodeEls = [];
  function paramText(n) {
    var p = n.params || {}, keys = Object.keys(p);
    if (!keys.length) return "";
    if (n.kind === "timeout") return p.duration_s + " s, " + p.clock + " clock";
    if (n.kind === "retry") return "up to " + p.num_failures + " attempts";
    if (n.kind === "guard") return keys.filter(function (k) { return k !== "condition"; })
      .map(function (k) { return k + "=" + p[k]; }).join(", ") || p.condition;
    return keys.map(function (k) { return k + "=" + (Array.isArray(p[k]) ? "[" + p[k].join(",") + "]" : p[k]); }).join(", ");
  }
  function kindLabel(n) {
    if (n.kind === "sequence") return n.memory ? "seq" : "seq\u2009reactive";
    if (n.kind === "selector") return n.memory ? "sel" : "sel\u2009reactive";
    return n.kind;
  }
  function buildNode(n) {
    var li = el("li");
    var row = el("div", { "class": "node kind-" + n.kind, id: "node-" + n.id });
    row.appendChild(el("span", { "class": "dot" }));
    row.appendChild(el("span", { "class": "kind" }, kindLabel(n)));
    row.appendChild(el("span", { "class": "name" }, n.name));
    var pt = paramText(n);
    if (pt && n.kind !== "skill") row.appendChild(el("span", { "class": "p" }, pt));
    var tip = n.name + " (" + n.cls + ", node " + n.id + ")";
    if (n.doc) tip += "\n" + n.doc;
    if (pt) tip += "\n" + pt.split(", ").join("\n");
    if (n.reads && n.reads.length) tip += "\nreads: " + n.reads.join(", ");
    if (n.writes && n.writes.length) tip += "\nwrites: " + n.writes.join(", ");
    row.title = tip;
    li.appendChild(row);
    nodeEls[n.id] = row;
    if (n.kind === "skill" && pt) {
      var pr = el("div", { "class": "sp" }, pt);
      pr.title = tip;
      li.appendChild(pr);
    }
    if (n.children && n.children.length) {
      var ul = el("ul");
      n.children.forEach(function (c) { ul.appendChild(buildNode(D.nodes[c])); });
      li.appendChild(ul);
    }
    return li;
  }
  var rootUl = el("ul");
  if (D.nodes && D.nodes.length) rootUl.appendChild(buildNode(D.nodes[0]));
  $("tree").appendChild(rootUl);
  $("legend").innerHTML = "";
  [["R", "var(--run)"], ["S", "var(--ok)"], ["F", "var(--fail)"], ["I", "var(--idle)"]].forEach(function (s) {
    var sw = el("span", { "class": "sw", style: "background:" + s[1] });
    $("legend").appendChild(sw);
    $("legend").appendChild(document.createTextNode(STATUS_NAME[s[0]]));
  });
  $("legend").appendChild(el("div", null, "outlined: ticked at this tick; hover a node for its parameters"));
  function drawTree(i) {
    var st = N ? at(D.status, i) : null, vis = N ? (at(D.visited, i) || []) : [];
    var vset = {};
    vis.forEach(function (v) { vset[v] = true; });
    for (var k = 0; k < nodeEls.length; k++) {
      if (!nodeEls[k]) continue;
      var s = st ? st.charAt(k) : "I";
      nodeEls[k].className = "node kind-" + D.nodes[k].kind + " st-" + s + (vset[k] ? " visited" : "");
    }
  }

  // ---------------------------------------------------------------- plots
  function Plot(canvas, series, opts) {
    this.c = canvas; this.series = series; this.opts = opts || {}; this.bg = null;
    var self = this;
    function seek(ev) {
      var r = canvas.getBoundingClientRect(), x = ev.clientX - r.left;
      var t = self.t0 + (x - self.L) / Math.max(1, self.W) * (self.t1 - self.t0);
      setTick(tickAtTime(t));
    }
    canvas.addEventListener("mousedown", function (ev) { seek(ev); self.drag = true; });
    canvas.addEventListener("mousemove", function (ev) { if (self.drag) seek(ev); });
    window.addEventListener("mouseup", function () { self.drag = false; });
  }
  Plot.prototype.layout = function () {
    var c = this.c, dpr = window.devicePixelRatio || 1;
    var w = c.clientWidth || 300, h = c.clientHeight || 120;
    c.width = Math.round(w * dpr); c.height = Math.round(h * dpr);
    this.dpr = dpr; this.w = w; this.h = h;
    this.L = 46; this.R = 8; this.Tp = 16; this.B = 18;
    this.W = w - this.L - this.R; this.H = h - this.Tp - this.B;
    this.t0 = N ? T[0] : 0; this.t1 = N ? Math.max(T[N - 1], T[0] + 1e-3) : 1;
    var lo = Infinity, hi = -Infinity;
    this.series.forEach(function (s) { s.data.forEach(function (v) { if (v !== null && isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; } }); });
    (this.opts.hlines || []).forEach(function (l) { if (l.fit && l.y !== null && isFinite(l.y)) { lo = Math.min(lo, l.y); hi = Math.max(hi, l.y); } });
    if (!isFinite(lo)) { lo = -1; hi = 1; }
    if (hi - lo < 1e-6) { hi += 1; lo -= 1; }
    var pad = (hi - lo) * 0.06; this.y0 = lo - pad; this.y1 = hi + pad;
    this.drawBackground();
  };
  Plot.prototype.X = function (t) { return this.L + (t - this.t0) / (this.t1 - this.t0) * this.W; };
  Plot.prototype.Y = function (v) { return this.Tp + (this.y1 - v) / (this.y1 - this.y0) * this.H; };
  function niceStep(range, n) {
    var raw = range / n, mag = Math.pow(10, Math.floor(Math.log10(raw))), f = raw / mag;
    return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
  }
  Plot.prototype.drawBackground = function () {
    var g = this.c.getContext("2d"), self = this;
    g.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    g.clearRect(0, 0, this.w, this.h);
    g.font = "10px sans-serif"; g.fillStyle = "#555"; g.strokeStyle = "#e3e3e3"; g.lineWidth = 1;
    var ys = niceStep(this.y1 - this.y0, 4);
    for (var y = Math.ceil(this.y0 / ys) * ys; y <= this.y1; y += ys) {
      var py = Math.round(this.Y(y)) + 0.5;
      g.beginPath(); g.moveTo(this.L, py); g.lineTo(this.L + this.W, py); g.stroke();
      g.textAlign = "right"; g.fillText(+y.toPrecision(4), this.L - 4, py + 3);
    }
    var ts = niceStep(this.t1 - this.t0, 6);
    for (var t = Math.ceil(this.t0 / ts) * ts; t <= this.t1; t += ts) {
      var px = Math.round(this.X(t)) + 0.5;
      g.beginPath(); g.moveTo(px, this.Tp); g.lineTo(px, this.Tp + this.H); g.stroke();
      g.textAlign = px > this.L + this.W - 14 ? "right" : "center";
      g.fillText(+t.toPrecision(4) + " s", Math.min(px, this.L + this.W), this.h - 5);
    }
    g.strokeStyle = "#999"; g.strokeRect(this.L + 0.5, this.Tp + 0.5, this.W, this.H);
    (this.opts.hlines || []).forEach(function (l) {
      if (l.y === null || !isFinite(l.y) || l.y < self.y0 || l.y > self.y1) return;
      g.save(); g.strokeStyle = l.color; g.setLineDash([5, 4]); g.beginPath();
      g.moveTo(self.L, self.Y(l.y)); g.lineTo(self.L + self.W, self.Y(l.y)); g.stroke(); g.restore();
      g.fillStyle = l.color; g.textAlign = "left"; g.fillText(l.label, self.L + 4, self.Y(l.y) - 3);
    });
    g.save(); g.beginPath(); g.rect(this.L, this.Tp, this.W, this.H); g.clip();
    this.series.forEach(function (s) {
      g.strokeStyle = s.color; g.lineWidth = 1.1; g.beginPath();
      var pen = false, step = Math.max(1, Math.floor(N / (self.W * 2)));
      for (var i = 0; i < N; i += step) {
        var v = s.data[i];
        if (v === null || !isFinite(v)) { pen = false; continue; }
        var x = self.X(T[i]), y = self.Y(v);
        if (pen) g.lineTo(x, y); else { g.moveTo(x, y); pen = true; }
      }
      g.stroke();
    });
    g.restore();
    var lx = this.L + 6;
    g.textAlign = "left"; g.font = "bold 10px sans-serif"; g.fillStyle = "#333";
    g.fillText(this.opts.title || "", this.L, 11);
    lx = this.L + g.measureText(this.opts.title || "").width + 12; g.font = "10px sans-serif";
    this.series.forEach(function (s) {
      g.fillStyle = s.color; g.fillRect(lx, 4, 10, 3); g.fillStyle = "#333"; g.fillText(s.name, lx + 13, 11);
      lx += g.measureText(s.name).width + 26;
    });
    var copy = document.createElement("canvas");  // the background, kept to draw the cursor over (no read-back)
    copy.width = this.c.width; copy.height = this.c.height;
    copy.getContext("2d").drawImage(this.c, 0, 0);
    this.bg = copy;
  };
  Plot.prototype.cursor = function (i) {
    if (!this.bg) return;
    var g = this.c.getContext("2d"), self = this;
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.clearRect(0, 0, this.c.width, this.c.height);
    g.drawImage(this.bg, 0, 0);
    if (!N) return;
    g.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    var x = Math.round(this.X(T[i])) + 0.5;
    g.strokeStyle = "#000"; g.lineWidth = 1; g.beginPath(); g.moveTo(x, this.Tp); g.lineTo(x, this.Tp + this.H); g.stroke();
    g.font = "10px sans-serif";
    var txt = this.series.map(function (s) { return s.name + " " + fmt(s.data[i], 1); }).join("  ");
    var tw = g.measureText(txt).width + 8, bx = Math.min(x + 4, this.L + this.W - tw);
    g.fillStyle = "rgba(255,255,255,0.88)"; g.fillRect(bx, this.Tp + 2, tw, 14);
    g.fillStyle = "#111"; g.textAlign = "left"; g.fillText(txt, bx + 4, this.Tp + 12);
    this.series.forEach(function (s) {
      var v = s.data[i]; if (v === null || !isFinite(v)) return;
      g.fillStyle = s.color; g.beginPath(); g.arc(x, self.Y(v), 2.6, 0, 2 * Math.PI); g.fill();
    });
  };
  var W = D.w || [[], [], [], [], [], []];
  var cmag = [];
  for (var i = 0; i < N; i++) {
    var fx = D.cf[3 * i], fy = D.cf[3 * i + 1], fz = D.cf[3 * i + 2];
    cmag.push(fx === null || at(D.csrc, i) !== "perception estimate" ? null : Math.sqrt(fx * fx + fy * fy + fz * fz));
  }
  var plots = [
    new Plot($("plotF"), [{ name: "Fx", color: "#d62728", data: W[0] }, { name: "Fy", color: "#2ca02c", data: W[1] },
                          { name: "Fz", color: "#1f77b4", data: W[2] }], { title: "force [N]" }),
    new Plot($("plotM"), [{ name: "Mx", color: "#d62728", data: W[3] }, { name: "My", color: "#2ca02c", data: W[4] },
                          { name: "Mz", color: "#1f77b4", data: W[5] }], { title: "moment [N m]" }),
    new Plot($("plotC"), [{ name: "|F| averaged", color: "#111", data: D.f }].concat(
               D.csrc.some(function (c) { return c[1] === "perception estimate"; }) ?
               [{ name: "|F| perception estimate", color: "#e377c2", data: cmag }] : []),
             { title: "contact force [N]", hlines: [{ y: D.limit_n, label: "force limit " + D.limit_n + " N", color: "#d9342b" },
                                                    { y: D.touch_n, label: "touch " + D.touch_n + " N", color: "#888", fit: true }] })
  ];

  // ---------------------------------------------------------------- geometry
  function rotm(rx, ry, rz) {
    var a = Math.sqrt(rx * rx + ry * ry + rz * rz);
    if (a < 1e-12) return [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    var x = rx / a, y = ry / a, z = rz / a, c = Math.cos(a), s = Math.sin(a), C = 1 - c;
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]];
  }
  function poseAt(arr, i) {
    if (!arr) return null;
    var v = arr.slice(6 * i, 6 * i + 6);
    if (v.length < 6 || v.some(function (x) { return x === null; })) return null;
    return { R: rotm(v[3], v[4], v[5]), t: [v[0], v[1], v[2]] };
  }
  function apply(P, p) {
    var R = P.R;
    return [R[0][0] * p[0] + R[0][1] * p[1] + R[0][2] * p[2] + P.t[0],
            R[1][0] * p[0] + R[1][1] * p[1] + R[1][2] * p[2] + P.t[1],
            R[2][0] * p[0] + R[2][1] * p[1] + R[2][2] * p[2] + P.t[2]];
  }
  function rot(P, v) { var R = P.R; return [R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2], R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2], R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2]]; }
  function corners(b) {
    var out = [], h = [b.size[0] / 2, b.size[1] / 2, b.size[2] / 2];
    for (var sx = -1; sx <= 1; sx += 2) for (var sy = -1; sy <= 1; sy += 2) for (var sz = -1; sz <= 1; sz += 2)
      out.push([b.xyz[0] + sx * h[0], b.xyz[1] + sy * h[1], b.xyz[2] + sz * h[2]]);
    return out;
  }
  function hull(pts) {  // Andrew's monotone chain, 2D
    pts = pts.slice().sort(function (a, b) { return a[0] - b[0] || a[1] - b[1]; });
    if (pts.length < 3) return pts;
    function cross(o, a, b) { return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]); }
    var lower = [], upper = [], i;
    for (i = 0; i < pts.length; i++) { while (lower.length >= 2 && cross(lower[lower.length - 2], lower[lower.length - 1], pts[i]) <= 0) lower.pop(); lower.push(pts[i]); }
    for (i = pts.length - 1; i >= 0; i--) { while (upper.length >= 2 && cross(upper[upper.length - 2], upper[upper.length - 1], pts[i]) <= 0) upper.pop(); upper.push(pts[i]); }
    upper.pop(); lower.pop();
    return lower.concat(upper);
  }
  var G = D.geometry;
  var plateCorners = G ? G.plate.boxes.map(function (b) { return { name: b.name, c: corners(b) }; }) : [];

  function View(host, h, v, title, axisNames) {
    this.host = host; this.h = h; this.v = v; this.title = title; this.axisNames = axisNames;
    this.zoom = 1; this.follow = false; this.center = null;
    var self = this;
    var tools = el("div", { "class": "tools" });
    var bIn = el("button", { title: "zoom in" }, "+"), bOut = el("button", { title: "zoom out" }, "\u2212");
    var bFit = el("button", { title: "whole receptacle" }, "fit");
    var lab = el("label"), cb = el("input", { type: "checkbox" });
    lab.appendChild(cb); lab.appendChild(document.createTextNode(" follow contact"));
    tools.appendChild(bIn); tools.appendChild(bOut); tools.appendChild(bFit); tools.appendChild(lab);
    host.appendChild(tools);
    this.svg = sv("svg", { "aria-label": title });
    host.appendChild(this.svg);
    bIn.onclick = function () { self.zoom *= 1.6; self.redraw(); };
    bOut.onclick = function () { self.zoom = Math.max(0.25, self.zoom / 1.6); self.redraw(); };
    bFit.onclick = function () { self.zoom = 1; self.center = null; self.follow = false; cb.checked = false; self.redraw(); };
    cb.onchange = function () { self.follow = cb.checked; if (self.follow && self.zoom < 4) self.zoom = 6; self.redraw(); };
    this.svg.addEventListener("wheel", function (ev) { ev.preventDefault(); self.zoom = Math.max(0.25, self.zoom * (ev.deltaY < 0 ? 1.25 : 0.8)); self.redraw(); }, { passive: false });
  }
  View.prototype.fitBox = function () {
    var lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    if (G) G.receptacle.boxes.forEach(function (b) {
      if (b.name === "stand") return;
      for (var k = 0; k < 3; k++) { lo[k] = Math.min(lo[k], b.xyz[k] - b.size[k] / 2); hi[k] = Math.max(hi[k], b.xyz[k] + b.size[k] / 2); }
    });
    if (!isFinite(lo[0])) { lo = [-0.6, -0.6, -0.05]; hi = [0.6, 0.6, 0.1]; }
    hi[2] = Math.max(hi[2], 0.12); lo[2] = Math.min(lo[2], -0.03);
    return { lo: lo, hi: hi };
  };
  View.prototype.redraw = function () { drawViewsAt(cur, [this]); };
  View.prototype.draw = function (i, state) {
    var svg = this.svg, w = this.host.clientWidth || 400, hh = this.host.clientHeight || 200, self = this;
    while (svg.firstChild) svg.removeChild(svg.firstChild);
    var defs = sv("defs"), mk = sv("marker", { id: "arrow-" + this.title.replace(/\W/g, ""), markerWidth: 8, markerHeight: 8, refX: 6, refY: 4, orient: "auto" });
    mk.appendChild(sv("path", { d: "M0,0 L8,4 L0,8 z", fill: "#d9342b" }));
    defs.appendChild(mk); svg.appendChild(defs);
    var fb = this.fitBox(), H = this.h, V = this.v;
    var spanH = fb.hi[H] - fb.lo[H], spanV = fb.hi[V] - fb.lo[V];
    var s = Math.min((w - 20) / spanH, (hh - 30) / spanV) * this.zoom;
    var cH = (fb.hi[H] + fb.lo[H]) / 2, cV = (fb.hi[V] + fb.lo[V]) / 2;
    if (this.follow && state.contactR) { cH = state.contactR[H]; cV = state.contactR[V]; }
    function X(p) { return w / 2 + (p[H] - cH) * s; }
    function Y(p) { return hh / 2 + 8 - (p[V] - cV) * s; }
    function project(pts) { return hull(pts.map(function (p) { return [X(p), Y(p)]; })); }
    function polyScreen(pts2, attrs) {
      var a = {}; for (var k in attrs) a[k] = attrs[k];
      a.points = pts2.map(function (p) { return p[0].toFixed(1) + "," + p[1].toFixed(1); }).join(" ");
      svg.appendChild(sv("polygon", a));
    }
    if (G) G.receptacle.boxes.forEach(function (b) {
      var c = corners(b);
      var fill = b.name === "stand" ? "#f0eee9" : (b.name === "base_plate" ? "#e4e1d8" : "#8b8f96");
      if (H === 0 && V === 1 && b.name === "stand") return;
      polyScreen(project(c), { fill: fill, stroke: "#6b6f75", "stroke-width": 0.6, "fill-opacity": b.name.indexOf("rail") === 0 ? 0.85 : 1 });
    });
    function drawPlate(P, style) {
      plateCorners.forEach(function (b) {
        var pts = b.c.map(function (p) { return apply(P, p); });
        polyScreen(project(pts), style(b.name));
      });
    }
    if (state.believed) drawPlate(state.believed, function (name) {
      return { fill: "none", stroke: "#e07b00", "stroke-width": 1.2, "stroke-dasharray": "5 3", opacity: name === "handle" ? 0.5 : 0.95 };
    });
    if (state.truth) drawPlate(state.truth, function (name) {
      return { fill: name === "handle" ? "#9ab8d8" : "#3a78b8", "fill-opacity": name === "plate" ? 0.28 : 0.45, stroke: "#1d4f85", "stroke-width": 0.9 };
    });
    if (state.contactR) {
      var cx = X(state.contactR), cy = Y(state.contactR);
      if (state.forceR) {
        var fh = state.forceR[H], fv = -state.forceR[V], len = Math.sqrt(fh * fh + fv * fv);
        var mag = Math.sqrt(state.forceR[0] * state.forceR[0] + state.forceR[1] * state.forceR[1] + state.forceR[2] * state.forceR[2]);
        if (len > 1e-9) {
          var L = Math.min(140, 14 + 1.6 * mag) * (len / Math.max(mag, 1e-9));
          var ex = cx + fh / len * L, ey = cy + fv / len * L;
          // the force acts on the plate at the contact: draw it ending at the point
          svg.appendChild(sv("line", { x1: (2 * cx - ex).toFixed(1), y1: (2 * cy - ey).toFixed(1), x2: cx.toFixed(1), y2: cy.toFixed(1),
                                       stroke: "#d9342b", "stroke-width": 2.2, "marker-end": "url(#arrow-" + this.title.replace(/\W/g, "") + ")" }));
        }
      }
      svg.appendChild(sv("circle", { cx: cx.toFixed(1), cy: cy.toFixed(1), r: 4.2, fill: "#d9342b", stroke: "#fff", "stroke-width": 1.2 }));
    }
    var t = sv("text", { x: 6, y: 13, "font-size": 11, "font-weight": 600, fill: "#333" }); t.textContent = this.title; svg.appendChild(t);
    var ax = sv("text", { x: 6, y: hh - 6, "font-size": 10, fill: "#666" });
    ax.textContent = this.axisNames + (this.zoom !== 1 ? "   zoom \u00d7" + this.zoom.toFixed(1) : "");
    svg.appendChild(ax);
    var bar = 0.1; while (bar * s > w / 4) bar /= 10; while (bar * s < 30) bar *= 2;
    svg.appendChild(sv("line", { x1: w - 10 - bar * s, y1: hh - 9, x2: w - 10, y2: hh - 9, stroke: "#333", "stroke-width": 2 }));
    var bt = sv("text", { x: w - 10 - bar * s / 2, y: hh - 13, "font-size": 9.5, fill: "#333", "text-anchor": "middle" });
    bt.textContent = (bar >= 0.1 ? (bar * 1000).toFixed(0) : (bar * 1000).toPrecision(2)) + " mm"; svg.appendChild(bt);
  };
  var views = [
    new View($("vtop"), 1, 0, "Top view", "y \u2192 (long side), x \u2191; blue: true plate, dashed orange: believed, red: contact point and force"),
    new View($("vside"), 1, 2, "Side view", "y \u2192, z \u2191 (looking along +x)"),
    new View($("vend"), 0, 2, "End view", "x \u2192, z \u2191 (looking along -y)")
  ];
  function stateAt(i) {
    var truth = poseAt(D.truth, i), believed = poseAt(D.believed, i);
    var shown = truth || believed, st = { truth: truth, believed: believed, contactR: null, forceR: null };
    var p = [D.cp[3 * i], D.cp[3 * i + 1], D.cp[3 * i + 2]];
    if (shown && p[0] !== null && p[0] !== undefined) {
      st.contactR = apply(shown, p);
      var F = [D.cf[3 * i], D.cf[3 * i + 1], D.cf[3 * i + 2]];
      if (F[0] !== null && F[0] !== undefined) st.forceR = rot(shown, F);
      st.contactP = p; st.forceP = F;
    }
    return st;
  }
  function drawViewsAt(i, which) {
    if (!N) return;
    var st = stateAt(i);
    (which || views).forEach(function (v) { v.draw(i, st); });
    return st;
  }
  function info(i, st) {
    var box = $("info"); box.innerHTML = "";
    function row(k, v) { box.appendChild(el("b", null, k)); box.appendChild(el("span", null, v)); }
    if (!N) { row("trace", "no ticks"); return; }
    var ok = at(D.ok, i) || [null, null];
    row("tick", D.t.length ? (i + " of " + (N - 1) + ", t = " + fmt(T[i], 2) + " s") : "");
    row("phase", at(D.phase, i) || "\u2013");
    row("failure mode", at(D.fm, i) || "none");
    row("sensors / workspace", (ok[0] === false ? "NOT sane" : "sane") + " / " + (ok[1] === false ? "REFUSED a pose" : "ok"));
    var src = at(D.csrc, i), kind = at(D.ckind, i);
    if (st && st.contactP) {
      var F = st.forceP, mag = Math.sqrt(F[0] * F[0] + F[1] * F[1] + F[2] * F[2]);
      row("contact", "(" + st.contactP.map(function (v) { return fmt(v * 1000, 1); }).join(", ") + ") mm in the plate frame \u2014 " + (kind || "") + ", " + src);
      row("contact force", "(" + F.map(function (v) { return fmt(v, 1); }).join(", ") + ") N, |F| " + fmt(mag, 1) + " N (plate axes)");
    } else {
      row("contact", kind ? (kind + (src ? ", " + src : "")) : "none drawn (averaged force below " + D.min_contact_n + " N, or no estimate)");
    }
    if (st && st.truth && st.believed) {
      var d = [0, 1, 2].map(function (k) { return (st.believed.t[k] - st.truth.t[k]) * 1000; });
      row("belief \u2212 truth", "(" + d.map(function (v) { return fmt(v, 2); }).join(", ") + ") mm, plate origin");
    }
  }

  // ---------------------------------------------------------------- controls
  var slider = $("slider");
  slider.max = Math.max(0, N - 1);
  [0.25, 0.5, 1, 2, 5, 10, 30].forEach(function (s) {
    var o = el("option", { value: s }, s + "\u00d7"); if (s === 1) o.selected = true; $("speed").appendChild(o);
  });
  $("speed").onchange = function () { speed = parseFloat(this.value); };
  function setTick(i) {
    if (!N) return;
    cur = Math.max(0, Math.min(N - 1, i | 0));
    slider.value = cur;
    simClock = T[cur];
    render();
  }
  function render() {
    if (!N) { info(0, null); return; }
    $("readout").textContent = "tick " + cur + " / " + (N - 1) + "   t = " + fmt(T[cur], 2) + " s";
    drawTree(cur);
    plots.forEach(function (p) { p.cursor(cur); });
    var st = drawViewsAt(cur);
    info(cur, st);
  }
  slider.addEventListener("input", function () { setTick(parseInt(slider.value, 10)); });
  $("back").onclick = function () { setTick(cur - 1); };
  $("fwd").onclick = function () { setTick(cur + 1); };
  function frame(ts) {
    if (!playing) return;
    if (lastFrame !== null) {
      simClock += (ts - lastFrame) / 1000 * speed;
      var i = tickAtTime(simClock);
      if (i >= N - 1) { cur = N - 1; playing = false; $("play").innerHTML = "&#9654;"; }
      else cur = i;
      slider.value = cur; render();
    }
    lastFrame = ts;
    if (playing) requestAnimationFrame(frame);
  }
  function togglePlay() {
    if (!N) return;
    playing = !playing;
    $("play").innerHTML = playing ? "&#10074;&#10074;" : "&#9654;";
    if (playing) { if (cur >= N - 1) cur = 0; simClock = T[cur]; lastFrame = null; requestAnimationFrame(frame); }
  }
  $("play").onclick = togglePlay;
  document.addEventListener("keydown", function (ev) {
    if (ev.target && ev.target.tagName === "SELECT") return;
    if (ev.key === " ") { ev.preventDefault(); togglePlay(); }
    else if (ev.key === "ArrowRight") { ev.preventDefault(); setTick(cur + (ev.shiftKey ? 100 : 1)); }
    else if (ev.key === "ArrowLeft") { ev.preventDefault(); setTick(cur - (ev.shiftKey ? 100 : 1)); }
    else if (ev.key === "Home") setTick(0);
    else if (ev.key === "End") setTick(N - 1);
  });
  function layoutAll() { plots.forEach(function (p) { p.layout(); }); render(); }
  window.addEventListener("resize", layoutAll);

  // start where something happens: the first tick with a contact point, else the first tick
  var start = 0;
  for (var k = 0; k < N; k++) { if (D.cp[3 * k] !== null) { start = k; break; } }
  var hash = /[#&]tick=(\d+)/.exec(location.hash || "");
  if (hash) start = parseInt(hash[1], 10);
  cur = Math.min(start, Math.max(0, N - 1));
  slider.value = cur; simClock = N ? T[cur] : 0;
  layoutAll();
  if (!errors.length) document.body.setAttribute("data-replay", "ready");
})();
</script>
</body>
</html>
"""
