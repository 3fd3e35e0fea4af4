"""One self-contained HTML page per run: ``report.html``.

Read through the public results contract (:class:`~niswarm.orchestrator.Results`): the
header from ``run.json``, the certificate recomputed from the scenario as run
(:func:`~niswarm.orchestrator.certify`), the graph drawn as inline SVG, the metrics as
tables, the paper-style figures as inline SVG, the meshcat replay embedded in an
``<iframe srcdoc>`` and the scenario as TOML.  A time cursor (slider, click on a time
figure, or the replay's own clock) moves a line over the time figures and a dot per agent
over the XY trajectories, and seeks the replay.  No outside request: every byte is inline.

Timeline events (today: the target events that split the metrics' segments) come from
:data:`EVENT_SOURCES`; noisy and faulty runs add theirs there (lost packets, failures,
re-certification) — see :class:`EventKind`.
"""

from __future__ import annotations

import enum
import html
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from niswarm.models import peak, settle_time
from niswarm.orchestrator import (
    Results,
    Scenario,
    ScenarioError,
    certify,
    loads_scenario,
)
from niswarm.orchestrator.results import Recording, RecordingError, open_rows, write_text_atomic

from ._envelope import PLOT_ROWS, plot_recording, report_recording, segment_mask
from ._plots import plot_figures
from ._recording import frame_times, replay_fps, replay_recording
from ._report_cert import certificate_html, json_for_script
from ._report_figs import SvgFigure, svg_figure
from ._report_graph import graph_svg
from ._report_page import BRIDGE_JS, CSS, PAGE_JS
from ._report_toml import toml_dumps
from ._style import group_hex

__all__ = [
    "EVENT_SOURCES",
    "ReportParts",
    "assemble_report",
    "report_parts",
    "report_svgs",
    "SECTIONS",
    "EventKind",
    "TimelineEvent",
    "report_html",
    "report_path",
    "timeline_events",
    "write_report",
]

SECTIONS = ("overview", "certificate", "graph", "metrics", "figures", "replay", "scenario")
_TRAJ_FPS = 10.0  # agent dots on the XY figure: positions sampled at 10 per second
_TRAJ_POINTS = 6_000  # ... or fewer, so a long run's page data stay small (10 minutes at 10 per second)


class EventKind(enum.StrEnum):
    """What happened at a point of the timeline."""

    TARGET = "target"
    FAILURE = "failure"      # an agent failed (motor stop, landing)
    DETECTION = "detection"  # the base station removed it from the graph
    GROUND = "ground"        # it reached the ground


_EVENT_COLOURS = {EventKind.TARGET: "#7b8088", EventKind.FAILURE: "#c0392b",
                  EventKind.DETECTION: "#d68910", EventKind.GROUND: "#6c3483"}


@dataclass(frozen=True, slots=True)
class TimelineEvent:
    """One mark on the report's timeline: time [s], kind and a short plain-text label."""

    t: float
    kind: EventKind
    label: str


def _target_events(results: Results) -> Iterable[TimelineEvent]:
    """Segment boundaries of ``metrics.json`` (a target starts or changes motion)."""
    segments = (results.metrics or {}).get("segments", [])
    for seg in segments[1:]:
        yield TimelineEvent(float(seg["t_start"]), EventKind.TARGET, "target event: new metrics segment")


def _failure_events(results: Results) -> Iterable[TimelineEvent]:
    """Each agent failure of ``metrics.json["failures"]``: when it failed, when the base
    station removed it (if it did before the end) and when it reached the ground."""
    for f in (results.metrics or {}).get("failures", []):
        agent, mode = f.get("agent", "?"), f.get("mode", "?")
        if f.get("t_failure_s") is not None:
            yield TimelineEvent(float(f["t_failure_s"]), EventKind.FAILURE, f"{agent} {mode}")
        if f.get("detected") and f.get("t_detected_s") is not None:
            verdict = "every condition holds" if f.get("ok") else "the remaining graph breaks a condition"
            yield TimelineEvent(float(f["t_detected_s"]), EventKind.DETECTION,
                                f"{agent} removed from the graph ({verdict})")
        if f.get("t_ground_s") is not None:
            yield TimelineEvent(float(f["t_ground_s"]), EventKind.GROUND, f"{agent} reached the ground")


# Each source reads one run and yields its events; add sources here (tuple: no mutation).
EVENT_SOURCES: tuple[Callable[[Results], Iterable[TimelineEvent]], ...] = (_target_events, _failure_events)


def timeline_events(results: Results) -> tuple[TimelineEvent, ...]:
    """Every event of the run from :data:`EVENT_SOURCES`, in time order."""
    return tuple(sorted((e for source in EVENT_SOURCES for e in source(results)), key=lambda e: e.t))


def report_path(directory: Path | str) -> Path:
    """Default report file: ``DIR/report.html``."""
    return Path(directory) / "report.html"


# --------------------------------------------------------------------------- inputs
@dataclass(frozen=True, slots=True, eq=False)
class _Inputs:
    results: Results
    scenario: Scenario | None
    scenario_problem: str | None
    recording: Recording | None
    recording_problem: str | None


def _recording(results: Results) -> Recording:
    """The run's recording (:attr:`Results.recording`), or for a long run the samples the
    report reads of it (:func:`report_recording`: memory bounded)."""
    rows = open_rows(results.directory)
    if rows is None or rows.n <= PLOT_ROWS:
        return results.recording
    return report_recording(results.directory, results.metrics)


def _inputs(results: Results) -> _Inputs:
    scenario, problem = None, None
    raw = results.run.get("scenario")
    try:
        scenario = (loads_scenario(raw, allow_unstable=True).scenario  # it ran: describe it
                    if isinstance(raw, Mapping) else None)
        if scenario is None:
            problem = "run.json holds no scenario"
    except ScenarioError as exc:
        problem = "the scenario in run.json does not validate: " + "; ".join(str(p) for p in exc.problems)
    recording, rec_problem = None, None
    try:
        recording = _recording(results)
    except (FileNotFoundError, RecordingError) as exc:
        rec_problem = str(exc)
    return _Inputs(results, scenario, problem, recording, rec_problem)


def _esc(value: Any) -> str:
    return html.escape(str(value))


def _fmt(value: Any, spec: str = ".6g") -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return format(float(value), spec) if math.isfinite(float(value)) else str(value)
    return _esc(value)


def _unavailable(why: str) -> str:
    return f'<p class="unavailable">Not available: {_esc(why)}</p>'


# --------------------------------------------------------------------------- sections
def _overview(inp: _Inputs) -> str:
    run = inp.results.run
    sc = run.get("scenario") if isinstance(run.get("scenario"), Mapping) else {}
    status = str(run.get("status", "unknown"))
    badge = "completed" if status == "completed" else "other"
    sim = sc.get("simulation", {}) if isinstance(sc.get("simulation"), Mapping) else {}
    plant = sc.get("plant", {}).get("model") if isinstance(sc.get("plant"), Mapping) else None
    facts = [
        ("status", f'<span class="badge {badge}" id="run-status">{_esc(status)}</span>'),
        ("duration", f'{_fmt(sim.get("duration"))} s scheduled, {_fmt(run.get("simulated_time_s"))} s simulated'),
        ("steps", f'{_esc(run.get("steps_completed", "—"))} of {_esc(run.get("n_steps", "—"))} '
                  f'(communication step {_fmt(sim.get("communication_step"))} s)'),
        ("wall time", f'{_fmt(run.get("wall_time_s"), ".3g")} s (FMU build excluded)'),
        ("real-time factor", f'{_fmt(run.get("real_time_factor"), ".3g")}×'),
        ("plant", _esc(plant) if plant else "—"),
        ("algorithm", f'{_esc(run.get("algorithm", "—"))}'
                      + (f', batched FMI calls: {_fmt(run.get("batched_fmi_calls"))}'
                         if "batched_fmi_calls" in run else "")),
        ("seed", _esc(run.get("seed", sc.get("seed", "—")))),
        ("scenario file", f'<code>{_esc(run.get("scenario_file", "—"))}</code>'),
    ]
    dl = "".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in facts)
    versions = run.get("versions") or {}
    vrows = "".join(f"<tr><td>{_esc(k)}</td><td>{_esc(v)}</td></tr>" for k, v in versions.items())
    fmus = run.get("fmus") or {}
    frows = "".join(f'<tr><td>{_esc(Path(str(p)).name)}</td><td '
                    f'class="hash">{_esc(h)}</td><td><code>{_esc(p)}</code></td></tr>'
                    for p, h in fmus.items())
    return (f'<dl class="facts">{dl}</dl><div class="figs"><div><h3>Versions</h3><table class="data" id="versions">'
            f"<tbody>{vrows}</tbody></table></div><div><h3>FMUs</h3><table class=\"data\" id=\"fmus\"><thead><tr>"
            f"<th>FMU</th><th>sha256</th><th>path</th></tr></thead><tbody>{frows}</tbody></table></div></div>")


def _controller_coefficients(inp: _Inputs) -> tuple[list[float] | None, list[float] | None]:
    loop = inp.results.run.get("loop")
    if isinstance(loop, Mapping) and "num" in loop and "den" in loop:
        return [float(v) for v in loop["num"]], [float(v) for v in loop["den"]]
    tf = inp.scenario.controller.transfer_function if inp.scenario is not None else None
    if tf is not None:
        return list(tf.num), list(tf.den)
    return None, None


def _certificate(inp: _Inputs) -> tuple[str, list[SvgFigure]]:
    if inp.scenario is None:
        return _unavailable(inp.scenario_problem or "no scenario"), []
    try:
        cert = certify(inp.scenario).to_dict()
    except ValueError as exc:
        return _unavailable(f"the certificate cannot be computed: {exc}"), []
    num, den = _controller_coefficients(inp)
    body, figs = certificate_html(cert, targets=[t.name for t in inp.scenario.targets], num=num, den=den)
    return ("<p class=\"desc\">Recomputed from the scenario as run (the numbers equal "
            "<code>niswarm check --json</code> on it).</p>" + body), figs


def _graph(inp: _Inputs) -> str:
    if inp.scenario is None:
        return _unavailable(inp.scenario_problem or "no scenario")
    sc = inp.scenario
    counts = (f"{len(sc.agents)} agents in {len(sc.groups)} groups, {len(sc.targets)} targets, "
              f"{len(sc.graph.edges)} edges, {len(sc.graph.links)} links, {len(sc.graph.pins)} pins")
    return f'<p class="desc">{counts}</p><div class="fig">{graph_svg(sc)}</div>'


def _group_segment_rows(rec: Recording, segments: Sequence[Mapping[str, Any]], thresholds: Sequence[float]) -> str:
    e_norm = np.linalg.norm(rec.e, axis=2)
    rows = []
    for g, name in enumerate(rec.group_names):
        worst = e_norm[:, rec.group_members(g)].max(axis=1)
        for j, seg in enumerate(segments):
            mask = segment_mask(rec.t, seg, last=j == len(segments) - 1)
            if not mask.any():
                continue
            t, err = rec.t[mask], worst[mask]
            value, when = peak(t, err)
            settles = "".join(f'<td class="num">{_fmt(settle_time(t, err, th))}</td>' for th in thresholds)
            rows.append(f'<tr data-group="{_esc(name)}" data-segment="{j}"><td><span class="sw" '
                        f'style="color:{group_hex(g)}">■</span> '
                        f'{_esc(name)}</td><td class="num">{_fmt(seg["t_start"])}–{_fmt(seg["t_end"])}</td>{settles}'
                        f'<td class="num">{_fmt(value)}</td><td class="num">{_fmt(when)}</td></tr>')
    return "".join(rows)


def _metrics(inp: _Inputs) -> str:
    metrics = inp.results.metrics
    if metrics is None:
        return _unavailable("the run recorded nothing (no metrics.json)")
    th = [float(v) for v in metrics.get("thresholds_m", [])]
    th_head = "".join(f"<th>settled to {v * 100:g} cm [s]</th>" for v in th)
    seg_rows = "".join(
        f'<tr data-segment="{j}"><td class="num">{_fmt(s["t_start"])}</td><td class="num">{_fmt(s["t_end"])}</td>'
        + "".join(f'<td class="num">{_fmt(s["settle_time_s"].get(f"{v:g}"))}</td>' for v in th)
        + f'<td class="num">{_fmt(s["peak_e_norm_m"])}</td><td class="num">{_fmt(s["t_peak_s"])}</td></tr>'
        for j, s in enumerate(metrics.get("segments", [])))
    out = ['<p class="desc">Settle time: from when the worst agent\'s ‖e_i‖ stays below the threshold to the '
           "segment's end (— : not within the segment). Segments split at target events.</p>",
           f'<h3>Per segment (all agents)</h3><table class="data" id="metrics-segments"><thead><tr><th>t start [s]</th>'
           f"<th>t end [s]</th>{th_head}<th>peak ‖e‖ [m]</th><th>at t "
           f"[s]</th></tr></thead><tbody>{seg_rows}</tbody></table>"]
    rec = inp.recording
    if rec is not None:
        out.append(f'<h3>Per group and segment</h3><table class="data" id="metrics-groups"><thead><tr><th>group</th>'
                   f"<th>segment [s]</th>{th_head}<th>peak ‖e‖ [m]</th><th>at t [s]</th></tr></thead><tbody>"
                   f"{_group_segment_rows(rec, metrics.get('segments', []), th)}</tbody></table>")
    if isinstance(metrics.get("groups"), Mapping):
        out.append(_steady_table(metrics["groups"], metrics.get("segments", []), th,
                                 float(metrics.get("moving_average_s", 1.0))))
    out.append(_agent_table(metrics.get("agents", {}), rec))
    if not metrics.get("complete", True):
        out.append('<p class="flag bad">The run did not complete: these figures cover what was recorded.</p>')
    return "".join(out)


def _steady_table(groups: Mapping[str, Mapping[str, Any]], segments: Sequence[Mapping[str, Any]],
                  thresholds: Sequence[float], window: float) -> str:
    """``metrics.json["groups"]``: per group and segment, the steady window's RMS and 95th
    percentile of ‖e_i‖, the moving-average settle times, and the command saturation time."""
    rows = []
    for g, (name, entry) in enumerate(groups.items()):
        sat = entry.get("saturation_time_s")
        for j, seg in enumerate(entry.get("segments", [])):
            span = (f'{_fmt(segments[j]["t_start"])}–{_fmt(segments[j]["t_end"])}' if j < len(segments) else str(j))
            ma = seg.get("ma_settle_time_s", {})
            rows.append(f'<tr data-group="{_esc(name)}" data-segment="{j}"><td '
                        f'style="color:{group_hex(g)}">{_esc(name)}</td>'
                        f'<td class="num">{span}</td><td class="num">{_fmt(seg.get("steady_from_s"))}</td>'
                        f'<td class="num">{_fmt(seg.get("rms_e_norm_m"))}</td><td '
                        f'class="num">{_fmt(seg.get("p95_e_norm_m"))}</td>'
                        + "".join(f'<td class="num">{_fmt(ma.get(f"{v:g}"))}</td>' for v in thresholds)
                        + f'<td class="num">{_fmt(sat) if j == 0 else ""}</td></tr>')
    ma_head = "".join(f"<th>{window:g} s mean settled to {v * 100:g} cm [s]</th>" for v in thresholds)
    return ('<h3>Per group and segment: steady state</h3><p class="desc">Over each segment&#39;s second half (from '
            '"steady from"): RMS and 95th percentile of every agent&#39;s ‖e_i‖; settle times of the moving mean of '
            "the worst agent's ‖e_i‖ (for noisy runs); time any agent's command was saturated (quadcopters).</p>"
            '<table class="data" id="metrics-steady"><thead><tr><th>group</th><th>segment [s]</th><th>steady from '
            f'[s]</th><th>RMS ‖e‖ [m]</th><th>p95 ‖e‖ [m]</th>{ma_head}<th>saturated [s]</th></tr></thead><tbody>'
            f"{''.join(rows)}</tbody></table>")


def _agent_table(agents: Mapping[str, Mapping[str, float]], rec: Recording | None) -> str:
    keys = (("final_e_norm_m", "final ‖e‖ [m]"), ("rms_e_norm_m", "RMS ‖e‖ [m]"), ("peak_xi_norm_m", "peak ‖ξ‖ [m]"))
    optional = tuple((k, label)
                     for k, label in (("saturation_time_s", "saturated [s]"), ("packets_lost", "packets lost"))
                     if any(k in v for v in agents.values()))  # noisy / quadcopter runs only
    head = "".join(f"<th>{label}</th>" for _, label in keys + optional)
    groups: list[tuple[str, list[str]]] = (
        [(name, [rec.agents[i] for i in rec.group_members(g)]) for g, name in enumerate(rec.group_names)]
        if rec is not None else [("all", list(agents))])
    rows = []
    for g, (name, members) in enumerate(groups):
        vals = [agents[a] for a in members if a in agents]
        if vals:
            summary = (max(v["final_e_norm_m"] for v in vals),
                       math.sqrt(np.mean([v["rms_e_norm_m"] ** 2 for v in vals])),
                       max(v["peak_xi_norm_m"] for v in vals))
            rows.append(f'<tr class="group-row" data-group="{_esc(name)}"><td style="color:{group_hex(g)}">group '
                        f"{_esc(name)} (max / RMS / max)</td>"
                        + "".join(f'<td class="num">{_fmt(v)}</td>' for v in summary)
                        + "".join(f'<td class="num">'
                                  f'{_fmt(sum(v.get(k, 0) for v in vals)) if k == "packets_lost" else ""}</td>'
                                  for k, _ in optional) + "</tr>")
        for a in members:
            if a in agents:
                rows.append(f'<tr data-agent="{_esc(a)}"><td>{_esc(a)}</td>'
                            + "".join(f'<td class="num">{_fmt(agents[a].get(k))}</td>' for k, _ in keys + optional)
                            + "</tr>")
    return (f'<h3>Per group and agent</h3><table class="data" id="metrics-agents"><thead><tr><th>agent</th>{head}</tr>'
            f"</thead><tbody>{''.join(rows)}</tbody></table>")


_FIGURE_IDS = {"trajectories_xy": "fig-traj", "xi_norm": "fig-xi", "tracking_error": "fig-err",
               "eigenvalue_loci": "fig-loci"}  # plot file stem -> the report's figure id
_CAPTIONS = {"fig-traj": "XY trajectories (paper Fig. 7a/9a): ○ start, △ end, ★ target; dots follow the time "
                         "cursor.",
             "fig-xi": "‖ξ_i(t)‖ per agent (paper Fig. 7b/9b); click to move the time cursor.",
             "fig-err": "‖e_i(t)‖ per agent, log scale, with the 5 cm and 1 cm lines; click to move the time "
                        "cursor.",
             "fig-loci": "Eigenvalue loci of L_ii ⊗ N(jω)/(jω)² per group with the critical point 1/σ (paper Fig. "
                         "4b)."}


def report_svgs(figures: Mapping[str, Figure]) -> dict[str, SvgFigure]:
    """The report's inline SVGs (by figure id) of the plots (by file stem, as
    :func:`plot_figures` makes them); the figures' layouts are frozen in passing."""
    return {_FIGURE_IDS[stem]: svg_figure(fig) for stem, fig in figures.items() if stem in _FIGURE_IDS}


def _figures(parts: ReportParts, figs: Mapping[str, SvgFigure]) -> str:
    if parts.recording_problem is not None:
        return _unavailable(parts.recording_problem)
    out = [_timeline(parts.events), '<div class="figs">']
    for fid in _CAPTIONS:  # page order
        if fid in figs:
            cls = ' class="fig full"' if fid == "fig-loci" else ' class="fig"'
            out.append(f'<figure{cls} id="{fid}">{figs[fid].svg}<figcaption>{_CAPTIONS[fid]}</figcaption></figure>')
    out.append("</div>")
    return "".join(out)


def _timeline(events: Sequence[TimelineEvent]) -> str:
    marks = "".join(f'<a data-seek="{e.t!r}" data-kind="{e.kind.value}" title="{_esc(e.label)}">t = {e.t:.2f} s: '
                    f'{_esc(e.label)}</a>'
                    for e in events)
    return f'<div class="events" id="timeline">{("timeline: " + marks) if marks else "no timeline events"}</div>'


def _cursor_bar(rec: Recording | None) -> str:
    """The page-wide time cursor (under the navigation bar, always in view)."""
    if rec is None:
        return ""
    t0, t1 = float(rec.t[0]), float(rec.t[-1])
    return (f'<div class="cursor-bar" id="cursor-bar"><button id="cursor-play" type="button" title="play the '
            f'replay">▶</button>'
            f'<input id="cursor" type="range" min="{t0!r}" max="{t1!r}" step="any" value="{t0!r}" aria-label="time '
            f'cursor">'
            f'<span class="time" id="cursor-time">t = {t0:.2f} s</span></div>')


def _replay(parts: ReportParts, page: str) -> str:
    if parts.recording_problem is not None:
        return _unavailable(parts.recording_problem)
    cut = page.rindex("</body>")
    page = page[:cut] + BRIDGE_JS + page[cut:]
    return ('<p class="desc">meshcat replay embedded in the page (drag to orbit, scroll to zoom; meshcat\'s '
            "panel has play, pause and speed). It follows the time cursor and drives it while playing.</p>"
            f'<iframe class="replay" id="replay-frame" title="3D replay" srcdoc="{_attribute(page)}"></iframe>')


def _attribute(text: str) -> str:
    """``text`` inside a double-quoted attribute: only ``&`` and ``"`` need escaping there."""
    return text.replace("&", "&amp;").replace('"', "&quot;")


def _scenario_toml(inp: _Inputs) -> str:
    raw = inp.results.run.get("scenario")
    if not isinstance(raw, Mapping):
        return _unavailable("run.json holds no scenario")
    try:
        text = toml_dumps(raw)
    except (TypeError, ValueError) as exc:
        return _unavailable(f"the scenario cannot be written as TOML: {exc}")
    return (f'<details id="scenario-details"><summary>scenario as run (TOML, {len(text.splitlines())} lines; '
            f'built-in plant overrides applied)</summary><pre class="toml" '
            f'id="scenario-toml">{_esc(text)}</pre></details>')


def _traj_data(rec: Recording) -> dict[str, Any]:
    t0, t1 = float(rec.t[0]), float(rec.t[-1])
    if t1 > t0:
        times = frame_times(t0, t1, fps=replay_fps(t0, t1, fps=_TRAJ_FPS, budget=_TRAJ_POINTS))
    else:
        times = np.array([t0])
    xy = np.stack([np.stack([np.interp(times, rec.t, rec.y[:, i, d]) for d in range(2)], axis=-1)
                   for i in range(rec.m)], axis=1)  # (k, m, 2)
    return {"t": np.round(times, 6).tolist(), "xy": np.round(xy, 4).tolist(),
            "colors": [group_hex(int(g)) for g in rec.groups]}


def _section(sid: str, title: str, body: str) -> str:
    return f'<section id="{sid}" data-section="{sid}"><h2>{title}</h2>{body}</section>'


@dataclass(frozen=True, slots=True, eq=False)
class ReportParts:
    """The report page without its figures and replay (picklable, so a worker process can
    build it while others draw the figures and the replay).

    Attributes:
        head: the page from ``<!DOCTYPE html>`` to ``<main>`` (title, navigation, time cursor).
        before_figures: the run, certificate, graph and metrics sections.
        after_replay: the scenario section.
        events: the timeline events.
        recording_problem: why there are no figures and no replay, or None (the run recorded).
        data: the page script's data, but the figures' geometry (``figures``).
    """

    head: str
    before_figures: str
    after_replay: str
    events: tuple[TimelineEvent, ...]
    recording_problem: str | None
    data: Mapping[str, Any]


def report_parts(directory: Path | str) -> ReportParts:
    """Everything of the report of the run in ``directory`` but its figures and replay.

    Raises:
        FileNotFoundError: when ``directory`` has no ``run.json``.
        RecordingError: when ``run.json`` is not a JSON object.
    """
    return _parts(_inputs(Results(directory)))


def _parts(inp: _Inputs) -> ReportParts:
    run = inp.results.run
    sc = run.get("scenario") if isinstance(run.get("scenario"), Mapping) else {}
    name = str(sc.get("name", inp.results.directory.name))
    description = str(sc.get("description", ""))
    events = timeline_events(inp.results)
    cert_body, _ = _certificate(inp)  # its figures are inline in the body; no cursor on them
    rec = inp.recording
    data = {"t0": float(rec.t[0]) if rec is not None else 0.0, "t1": float(rec.t[-1]) if rec is not None else 0.0,
            "timeFigures": ["fig-xi", "fig-err"],
            "traj": _traj_data(rec) if rec is not None else {"t": [], "xy": [], "colors": []},
            "events": [{"t": e.t, "kind": e.kind.value, "label": e.label, "color": _EVENT_COLOURS[e.kind]}
                       for e in events]}
    nav = "".join(f'<a href="#{sid}">{sid}</a>' for sid in SECTIONS)
    head = (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{_esc(name)} · niswarm report</title><style>{CSS}</style></head><body>"
            f'<header class="top"><h1 id="report-title">{_esc(name)}</h1><p class="desc" id="report-description">'
            f"{_esc(description)}</p></header><div "
            f"class=\"sticky\"><nav>{nav}</nav>{_cursor_bar(rec)}</div><main>")
    before = "".join([
        _section("overview", "Run", _overview(inp)),
        _section("certificate", "Stability certificate (Theorem 2)", cert_body),
        _section("graph", "Communication graph", _graph(inp)),
        _section("metrics", "Metrics", _metrics(inp)),
    ])
    problem = None if rec is not None else (inp.recording_problem or "no results.npz")
    return ReportParts(head=head, before_figures=before, after_replay=_section("scenario", "Scenario",
                                                                               _scenario_toml(inp)),
                       events=events, recording_problem=problem, data=data)


def assemble_report(parts: ReportParts, *, figures: Mapping[str, SvgFigure], replay_page: str | None) -> str:
    """The report page from its parts, the figures' inline SVGs (by figure id, from
    :func:`report_svgs`) and the meshcat replay page (None when nothing was recorded)."""
    recorded = parts.recording_problem is None
    figs = figures if recorded else {}
    d = dict(parts.data)
    data = {"t0": d["t0"], "t1": d["t1"],  # key order kept: the page is byte-stable
            "figures": {fid: figs[fid].geometry() for fid in _CAPTIONS if fid in figs and fid != "fig-loci"},
            "timeFigures": d["timeFigures"], "traj": d["traj"], "events": d["events"]}
    replay = _replay(parts, replay_page) if recorded and replay_page is not None else _unavailable(
        parts.recording_problem or "no replay")
    script = f"<script>{PAGE_JS}</script>" if recorded else ""
    return (parts.head + parts.before_figures + _section("figures", "Figures", _figures(parts, figs))
            + _section("replay", "3D replay", replay) + parts.after_replay
            + f'</main><script type="application/json" id="report-data">{json_for_script(data)}</script>{script}'
              "</body></html>")


def report_html(directory: Path | str, *, fps: float = 30.0) -> str:
    """The report page of the run in ``directory`` as a string (see the module docstring).

    Args:
        directory: a run directory (``run.json``, and ``results.npz``/``metrics.json`` when recorded).
        fps: frames per second the embedded replay samples, in (0, 50].

    Raises:
        FileNotFoundError: when ``directory`` has no ``run.json``.
        RecordingError: when ``run.json`` is not a JSON object.
    """
    inp = _inputs(Results(directory))
    parts = _parts(inp)
    figures: dict[str, SvgFigure] = {}
    page = None
    if inp.recording is not None:
        from ._meshcat_replay import meshcat_html

        figures = report_svgs(plot_figures(plot_recording(directory), inp.results.run.get("loop")))
        page = meshcat_html(replay_recording(directory, fps=fps), fps=fps)
    return assemble_report(parts, figures=figures, replay_page=page)


def write_report(directory: Path | str, out: Path | str | None = None, *, fps: float = 30.0) -> Path:
    """Write the run's self-contained report page (atomically); return its path.

    Args:
        directory: the run directory.
        out: output file (default ``DIR/report.html``).
        fps: frames per second the embedded replay samples, in (0, 50].
    """
    path = Path(out) if out is not None else report_path(directory)
    write_text_atomic(path, report_html(directory, fps=fps))
    return path
