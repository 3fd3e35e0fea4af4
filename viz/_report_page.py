"""The report page's fixed parts: style sheet, page script and the replay's message bridge."""

from __future__ import annotations

__all__ = ["BRIDGE_JS", "CSS", "PAGE_JS"]

CSS = ("""
:root { --fg: #1d232b; --muted: #5b6570; --line: #d9dee4; --ok: #11804a; --bad: #c0392b; --warn: #b8860b; }
* { box-sizing: border-box; }
body { margin: 0; font: 14px/1.5 system-ui, -apple-system, "Segoe UI", sans-serif; color: var(--fg); background: """
"""#f5f6f8; }
header.top { background: #fff; border-bottom: 1px solid var(--line); padding: 18px 28px 10px; }
header.top h1 { margin: 0 0 4px; font-size: 24px; }
.sticky { position: sticky; top: 0; z-index: 10; }
nav { background: #1d232b; padding: 6px 28px; }
nav a { color: #dfe6ee; margin-right: 18px; text-decoration: none; font-size: 13px; }
main { max-width: 1180px; margin: 0 auto; padding: 10px 28px 60px; }
section { background: #fff; border: 1px solid var(--line); border-radius: 8px; padding: 14px 20px; margin: 16px 0; }
section > h2 { margin: 2px 0 10px; font-size: 19px; }
h3 { font-size: 15px; margin: 18px 0 6px; } h4 { font-size: 14px; margin: 12px 0 4px; }
.desc { color: var(--muted); margin: 0 0 8px; }
.badge { display: inline-block; padding: 1px 10px; border-radius: 10px; font-weight: 600; color: #fff; }
.badge.completed { background: var(--ok); } .badge.other { background: var(--bad); }
dl.facts { display: grid; grid-template-columns: max-content 1fr; gap: 2px 16px; margin: 8px 0; }
dl.facts dt { color: var(--muted); } dl.facts dd { margin: 0; }
table.data { border-collapse: collapse; margin: 6px 0 10px; font-size: 13px; }
table.data th, table.data td { border-bottom: 1px solid var(--line); padding: 3px 10px; text-align: left; """
"""vertical-align: top; }
table.data th { background: #f0f2f5; font-weight: 600; }
table.data td .num, td.num { font-family: ui-monospace, "SFMono-Regular", monospace; }
tr.group-row td { font-weight: 600; background: #fafbfc; }
.num { font-family: ui-monospace, "SFMono-Regular", monospace; }
code, .hash { font-family: ui-monospace, monospace; font-size: 12px; word-break: break-all; }
.ok { color: var(--ok); font-weight: 700; } .bad { color: var(--bad); font-weight: 700; }
.verdict { font-size: 16px; font-weight: 600; } .flag { padding: 6px 10px; border-radius: 6px; background: #fdf1ef; }
.flag.warn { background: #fdf7e6; color: #6b5200; }
.formula { font-size: 16px; font-family: "STIX Two Math", "Cambria Math", serif; }
.fig { margin: 10px 0; } .fig svg { width: 100%; height: auto; max-width: 760px; display: block; }
.fig svg.wide { max-width: 1100px; } .fig figcaption { color: var(--muted); font-size: 12px; }
.figs { display: grid; grid-template-columns: 1fr 1fr; gap: 8px 20px; } .figs .full { grid-column: 1 / -1; }
.fig svg.graph { width: auto; max-width: 100%; height: auto; }
#fig-traj { grid-row: span 2; }
.cursor-bar { background: rgba(255,255,255,0.96); border-bottom: 1px solid var(--line); box-shadow: 0 1px 3px """
"""rgba(0,0,0,0.08);
  padding: 4px 28px; display: flex; gap: 12px; align-items: center; }
.cursor-bar input[type=range] { flex: 1; } .cursor-bar .time { font-family: ui-monospace, monospace; min-width: """
"""130px; }
.cursor-bar button { font: inherit; padding: 2px 10px; }
.events { font-size: 12px; color: var(--muted); } .events a { color: #0a6fb5; cursor: pointer; margin-right: 10px; }
iframe.replay { width: 100%; height: 560px; border: 1px solid var(--line); border-radius: 6px; background: #eef1f5; }
details > summary { cursor: pointer; font-weight: 600; }
pre.toml { background: #f6f8fa; padding: 10px 14px; border-radius: 6px; overflow: auto; font-size: 12.5px; }
.unavailable { color: var(--bad); }
@media (max-width: 900px) { .figs { grid-template-columns: 1fr; } }
""")

# The shared time cursor: a slider, the time figures' vertical lines, the agents' dots on the
# XY trajectories, the timeline's event marks and the embedded replay (postMessage both ways).
PAGE_JS = ("""
(function () {
  const data = JSON.parse(document.getElementById("report-data").textContent);
  const NS = "http://www.w3.org/2000/svg";
  const slider = document.getElementById("cursor");
  const readout = document.getElementById("cursor-time");
  const frame = document.getElementById("replay-frame");
  const frac = (v, lim, log) => log ? (Math.log10(v) - Math.log10(lim[0])) / (Math.log10(lim[1]) - """
"""Math.log10(lim[0]))
                                     : (v - lim[0]) / (lim[1] - lim[0]);
  const toSvg = (g, a, x, y) => [g.W * (a.x0 + a.w * frac(x, a.xlim, a.xlog)),
                                  g.H * (1 - a.y0 - a.h * frac(y, a.ylim, a.ylog))];
  const overlays = [];
  for (const [id, g] of Object.entries(data.figures)) {
    const svg = document.querySelector("#" + id + " svg");
    if (!svg || !g.axes.length) continue;
    const a = g.axes[0];
    const layer = document.createElementNS(NS, "g");
    layer.setAttribute("class", "niswarm-overlay");
    svg.appendChild(layer);
    const ov = { id: id, g: g, a: a, svg: svg, layer: layer, kind: data.timeFigures.includes(id) ? "time" : "xy" };
    if (ov.kind === "time") {
      for (const ev of data.events) {
        const x = g.W * (a.x0 + a.w * frac(ev.t, a.xlim, a.xlog));
        const mark = document.createElementNS(NS, "line");
        mark.setAttribute("x1", x); mark.setAttribute("x2", x);
        mark.setAttribute("y1", g.H * (1 - a.y0 - a.h)); mark.setAttribute("y2", g.H * (1 - a.y0));
        mark.setAttribute("stroke", ev.color); mark.setAttribute("stroke-dasharray", "3 3");
        mark.setAttribute("class", "event-mark"); layer.appendChild(mark);
      }
      ov.line = document.createElementNS(NS, "line");
      ov.line.setAttribute("class", "time-cursor");
      ov.line.setAttribute("stroke", "#c0392b"); ov.line.setAttribute("stroke-width", "1.2");
      ov.line.setAttribute("y1", g.H * (1 - a.y0 - a.h)); ov.line.setAttribute("y2", g.H * (1 - a.y0));
      layer.appendChild(ov.line);
      svg.style.cursor = "crosshair";
      svg.addEventListener("click", (e) => {
        const box = svg.getBoundingClientRect();
        const fx = ((e.clientX - box.left) / box.width - a.x0) / a.w;
        if (fx >= 0 && fx <= 1) setTime(a.xlim[0] + fx * (a.xlim[1] - a.xlim[0]), true);
      });
    } else {
      ov.dots = data.traj.colors.map((c) => {
        const dot = document.createElementNS(NS, "circle");
        dot.setAttribute("r", "4.5"); dot.setAttribute("fill", c); dot.setAttribute("stroke", "#fff");
        dot.setAttribute("class", "agent-dot"); layer.appendChild(dot); return dot;
      });
    }
    overlays.push(ov);
  }
  const trajIndex = (t) => {
    const ts = data.traj.t; let lo = 0, hi = ts.length - 1;
    while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid - 1; }
    return lo;
  };
  let current = data.t0;
  function setTime(t, seekReplay) {
    t = Math.min(data.t1, Math.max(data.t0, t));
    current = t;
    slider.value = t;
    readout.textContent = "t = " + t.toFixed(2) + " s";
    for (const ov of overlays) {
      if (ov.kind === "time") {
        const x = ov.g.W * (ov.a.x0 + ov.a.w * frac(t, ov.a.xlim, ov.a.xlog));
        ov.line.setAttribute("x1", x); ov.line.setAttribute("x2", x);
      } else {
        const k = trajIndex(t);
        data.traj.xy[k].forEach((p, i) => {
          const [x, y] = toSvg(ov.g, ov.a, p[0], p[1]);
          ov.dots[i].setAttribute("cx", x); ov.dots[i].setAttribute("cy", y);
        });
      }
    }
    if (seekReplay && frame && frame.contentWindow) frame.contentWindow.postMessage({ type: "niswarm-seek", t: t """
"""}, "*");
  }
  slider.addEventListener("input", () => setTime(parseFloat(slider.value), true));
  const play = document.getElementById("cursor-play");
  if (play) play.addEventListener("click", () => frame && frame.contentWindow &&
                                   frame.contentWindow.postMessage({ type: "niswarm-play" }, "*"));
  for (const a of document.querySelectorAll("[data-seek]")) a.addEventListener("click", () => """
"""setTime(parseFloat(a.dataset.seek), true));
  window.addEventListener("message", (e) => {
    const m = e.data || {};
    if (frame && e.source === frame.contentWindow && m.type === "niswarm-time" && typeof m.t === "number") {
      window.niswarmReport.replayTime = m.t;
      setTime(m.t, false);
    }
  });
  window.niswarmReport = { setTime: setTime, time: () => current, replayTime: null, data: data };
  setTime(data.t0, false);
})();
""")

# Runs inside the embedded meshcat replay: answers seek/play, reports its clock to the page.
BRIDGE_JS = ("""<script>
(function () {
  let last = null;
  window.addEventListener("message", (e) => {
    const m = e.data || {};
    // only the report page may steer (a library in meshcat's bundle re-posts messages to itself)
    if (!window.niswarm || e.source !== window.parent || window.parent === window) return;
    if (m.type === "niswarm-seek" && typeof m.t === "number") window.niswarm.seek(m.t);
    else if (m.type === "niswarm-play") window.niswarm.play();
  });
  const report = () => {
    const acts = (typeof viewer !== "undefined" && viewer.animator) ? viewer.animator.actions : [];
    if (window.niswarm && acts.length && window.parent !== window) {
      const t = window.niswarm.t0 + acts[0].time;
      if (last === null || Math.abs(t - last) > 0.05) { last = t; window.parent.postMessage({ type: """
""""niswarm-time", t: t }, "*"); }
    }
    setTimeout(report, 100);
  };
  report();
})();
</script>
""")
