"""report.html: certificate numbers vs `niswarm check --json`, tables vs metrics.json, the TOML
round trip, the graph, escaping; then one page in headless chromium (sections, requests,
WebGL replay, SVG data vs results.npz, the shared time cursor)."""

from __future__ import annotations

import contextlib
import html
import io
import json
import math
import re
import shutil
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from run_helpers import SCENARIOS, variant
from viz_browser import chromium_context, open_file  # noqa: F401
from viz_fixtures import HOSTILE_TITLE, write_synthetic_run

from niswarm.orchestrator import PlantKind, Results, loads_scenario, run_scenario
from niswarm.orchestrator.cli import main
from niswarm.viz import report_html, timeline_events, write_report

SECTIONS = ("overview", "certificate", "graph", "metrics", "figures", "replay", "scenario")


def _short(tmp: Path, name: str, duration: float) -> Path:
    return variant(tmp, name, replace={"duration = 40.0": f"duration = {duration!r}"})


@pytest.fixture(scope="module")
def exp1_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Exp 1 with double integrators for 2 s, through `niswarm run --report`."""
    tmp = tmp_path_factory.mktemp("exp1")
    with contextlib.redirect_stdout(io.StringIO()):
        code = main(["run", str(_short(tmp, "exp1", 2.0)), "--plant", "double-integrator",
                     "--out", str(tmp / "run"), "--report", "--quiet"])
    assert code == 0
    return tmp / "run"


@pytest.fixture(scope="module")
def exp2_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Exp 2 with double integrators for 26 s (past the target event at 25 s), no report yet."""
    tmp = tmp_path_factory.mktemp("exp2")
    result = run_scenario(_short(tmp, "exp2", 26.0), out_dir=tmp / "run", plant=PlantKind.DOUBLE_INTEGRATOR)
    assert result.completed
    return tmp / "run"


@pytest.fixture(scope="module")
def exp2_page(exp2_run: Path) -> str:
    return report_html(exp2_run, fps=10.0)


class _Cert(HTMLParser):
    """Collects every ``data-cert`` element's text, ``pre#scenario-toml`` and JSON blocks."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.cert: list[tuple[str, dict[str, str], str]] = []
        self.blocks: dict[str, str] = {}
        self._open: tuple[str, dict[str, str]] | None = None
        self._text = ""

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if "data-cert" in a or a.get("id") in {"certificate-json", "report-data", "scenario-toml"}:
            self._open, self._text = (tag, a), ""

    def handle_data(self, data: str) -> None:
        if self._open is not None:
            self._text += data

    def handle_endtag(self, tag: str) -> None:
        if self._open is not None and tag == self._open[0]:
            a = self._open[1]
            if "data-cert" in a:
                self.cert.append((a["data-cert"], a, self._text))
            else:
                self.blocks[a["id"]] = self._text
            self._open = None


def _parse(page: str) -> _Cert:
    p = _Cert()
    p.feed(page)
    return p


def _check_json(path: Path) -> dict:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["check", "--json", str(path)]) == 0
    return json.loads(out.getvalue())


def _at(d: dict, path: str):
    for part in path.split("."):
        d = d[int(part)] if isinstance(d, list) else d[part]
    return d


@pytest.mark.parametrize("name", ["exp1", "exp2"])
def test_certificate_numbers_equal_niswarm_check_json(name: str, exp1_run: Path, exp2_page: str,
                                                     tmp_path: Path) -> None:
    page = (exp1_run / "report.html").read_text(encoding="utf-8") if name == "exp1" else exp2_page
    # the shipped file, 40 s, with the plant the runs used (double integrators: the
    # quadcopter's certificate adds its inner-loop agent models)
    as_run = variant(tmp_path, name, replace={'model = "quadcopter"': 'model = "double-integrator"'})
    expected = _check_json(as_run)
    assert expected["agents"] == [] and _check_json(SCENARIOS / f"{name}.toml")["agents"]
    parsed = _parse(page)
    assert json.loads(parsed.blocks["certificate-json"]) == expected
    shown = {path for path, _, _ in parsed.cert}
    n_modes = sum(len(g["modes"]) for g in expected["groups"])
    assert {"sigma", "dc_gain", "sampled.step", "sampled.spectral_radius", "sampled.max_stable_step",
            "slowest_pole.pole.re", "slowest_pole.pole.im"} <= shown
    assert sum(1 for p in shown if re.fullmatch(r"groups\.\d+\.modes\.\d+\.spectral_radius", p)) == n_modes
    assert sum(1 for p in shown if re.fullmatch(r"groups\.\d+\.modes\.\d+\.roots\.\d+\.re", p)) == 3 * n_modes
    n_eta = sum(len(f["eta"]) * len(f["eta"][0]) for f in expected["formation"])
    assert sum(1 for p in shown if ".eta." in p) == n_eta
    for path, attrs, text in parsed.cert:  # written with 6 significant digits
        value = _at(expected, path)
        value = abs(value) if attrs.get("data-abs") else value
        assert float(text) == pytest.approx(value, rel=1e-5, abs=1e-12), path


def test_scenario_toml_round_trips_to_the_scenario_as_run(exp2_run: Path, exp2_page: str) -> None:
    text = _parse(exp2_page).blocks["scenario-toml"]
    run = Results(exp2_run).run
    assert loads_scenario(tomllib.loads(text)).scenario == loads_scenario(run["scenario"]).scenario
    assert 'model = "double-integrator"' in text and "duration = 26.0" in text


def _table(page: str, table_id: str) -> list[list[str]]:
    body = re.search(rf'<table class="data" id="{table_id}">.*?<tbody>(.*?)</tbody>', page, re.DOTALL).group(1)
    return [[html.unescape(re.sub(r"<[^>]+>", "", c)).strip()
             for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.DOTALL)]
            for row in re.findall(r"<tr[^>]*>(.*?)</tr>", body, re.DOTALL)]


def _num(cell: str) -> float | None:
    return None if cell == "—" else float(cell)


def test_metrics_tables_equal_metrics_json(exp1_run: Path, exp2_run: Path, exp2_page: str) -> None:
    metrics = Results(exp2_run).metrics
    rows = _table(exp2_page, "metrics-segments")
    assert len(rows) == len(metrics["segments"]) == 2  # split at the target event t = 25 s
    for row, seg in zip(rows, metrics["segments"], strict=True):
        want = [seg["t_start"], seg["t_end"], seg["settle_time_s"]["0.05"], seg["settle_time_s"]["0.01"],
                seg["peak_e_norm_m"], seg["t_peak_s"]]
        for cell, value in zip(row, want, strict=True):
            assert (_num(cell) is None) == (value is None)
            if value is not None:
                assert _num(cell) == pytest.approx(value, rel=1e-5)
    agents = {r[0]: r[1:] for r in _table(exp2_page, "metrics-agents") if not r[0].startswith("group")}
    for name, m in metrics["agents"].items():
        assert [float(v) for v in agents[name][:3]] == pytest.approx(
            [m["final_e_norm_m"], m["rms_e_norm_m"], m["peak_xi_norm_m"]], rel=1e-5)
        if "packets_lost" in m:  # the radio's count, when the run has one
            assert float(agents[name][-1]) == m["packets_lost"]
    # the worst group's peak per segment is the swarm's peak (computed independently of metrics.json)
    groups = _table(exp2_page, "metrics-groups")
    for seg in metrics["segments"]:
        peaks = [float(r[4]) for r in groups if r[1].startswith(f"{seg['t_start']:.6g}–")]
        assert len(peaks) == 2 and max(peaks) == pytest.approx(seg["peak_e_norm_m"], rel=1e-5)
    steady = _table(exp2_page, "metrics-steady")
    want = [(g, seg) for g, entry in metrics["groups"].items() for seg in entry["segments"]]
    assert len(steady) == len(want) == 4
    for row, (g, seg) in zip(steady, want, strict=True):
        assert row[0] == g
        assert [float(v) for v in row[2:5]] == pytest.approx(
            [seg["steady_from_s"], seg["rms_e_norm_m"], seg["p95_e_norm_m"]], rel=1e-5)
        for cell, th in zip(row[5:7], ("0.05", "0.01"), strict=True):
            value = seg["ma_settle_time_s"][th]
            assert (cell == "—") if value is None else float(cell) == pytest.approx(value, rel=1e-5)
    # one group: its row equals the whole swarm's segment row
    page1 = (exp1_run / "report.html").read_text(encoding="utf-8")
    assert _table(page1, "metrics-groups")[0][2:] == _table(page1, "metrics-segments")[0][2:]


def test_graph_draws_every_agent_target_edge_link_and_pin(exp2_run: Path, exp2_page: str) -> None:
    sc = loads_scenario(Results(exp2_run).run["scenario"]).scenario
    svg = re.search(r'<svg class="graph".*?</svg>', exp2_page, re.DOTALL).group(0)
    assert svg.count('class="agent"') == len(sc.agents) == 6
    assert svg.count('class="target"') == len(sc.targets) == 3
    assert svg.count('class="edge"') == len(sc.graph.edges) == 6
    assert svg.count('class="pin"') == len(sc.graph.pins) == 4
    assert svg.count('class="link positive"') == 1 and svg.count('class="link negative"') == 1
    assert '<g class="link negative" data-source="cf2" data-sink="cf6" data-weight="-1.0">' in svg
    again = re.search(r'<svg class="graph".*?</svg>', report_html(exp2_run, fps=10.0), re.DOTALL).group(0)
    assert again == svg  # deterministic layout


def test_timeline_has_the_target_event(exp2_run: Path, exp2_page: str) -> None:
    events = timeline_events(Results(exp2_run))
    assert [(e.t, e.kind.value) for e in events] == [(25.0, "target")]
    assert 'data-seek="25.0" data-kind="target"' in exp2_page


def test_non_rank_one_pinning_is_flagged(tmp_path: Path) -> None:
    # group A pinned by T1 at cf1 and by T2 at cf2: agents track different target mixtures
    path = variant(tmp_path, "exp2", replace={'{ target = "T2", agent = "cf1" }': '{ target = "T2", agent = "cf2" }'})
    run = tmp_path / "run"
    run.mkdir()
    scenario = loads_scenario(tomllib.loads(path.read_text())).scenario
    (run / "run.json").write_text(json.dumps({"scenario": scenario.model_dump(mode="json"), "status": "completed"}))
    page = report_html(run)
    flagged = re.findall(r'<div class="eta" data-group="(\w+)"><h4>(.*?)</h4><p class="flag bad">⚠ pinning is not '
                         r'rank one', page)
    # B inherits it: cf6 listens to cf1 - cf2, which no longer cancels
    assert [g for g, _ in flagged] == [f["group"] for f in _check_json(path)["formation"] if not f["rows_agree"]]
    assert [g for g, _ in flagged] == ["A", "B"]
    assert "agents track different target mixtures" in page
    assert 'id="figures"' in page and "Not available: no results.npz" in page  # no results: said, not faked


def test_hostile_name_without_a_valid_scenario_stays_text(tmp_path: Path) -> None:
    run = write_synthetic_run(tmp_path / "synthetic", n=401)
    page = report_html(run, fps=10.0)
    assert "<img" not in page and "<two groups>" not in page
    assert html.escape(HOSTILE_TITLE) in page
    assert page.count('<section id="') == len(SECTIONS)
    assert "Not available: the scenario in run.json does not validate" in page  # certificate, graph


def test_report_cli_writes_out(exp2_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r.html"
    assert main(["report", str(exp2_run), "--out", str(out), "--fps", "5"]) == 0
    assert f"report: {out}" in capsys.readouterr().out and out.stat().st_size > 500_000
    assert main(["report", str(tmp_path / "nothing")]) == 1  # no run.json: a message, no traceback
    assert "no run.json" in capsys.readouterr().err


# --------------------------------------------------------------------------- chromium
READY = ("window.niswarmReport && document.getElementById('replay-frame').contentWindow.niswarm !== undefined"
         " && document.getElementById('replay-frame').contentWindow.viewer.animator.actions.length > 0")


def _invert(geom: dict, x: float, y: float) -> tuple[float, float]:
    a = geom["axes"][0]
    fx, fy = (x / geom["W"] - a["x0"]) / a["w"], (1 - y / geom["H"] - a["y0"]) / a["h"]
    return (a["xlim"][0] + fx * (a["xlim"][1] - a["xlim"][0]), a["ylim"][0] + fy * (a["ylim"][1] - a["ylim"][0]))


@pytest.mark.browser
def test_report_in_chromium(chromium_context, exp2_run: Path, tmp_path: Path) -> None:  # noqa: F811
    run = tmp_path / "hostile"
    shutil.copytree(exp2_run, run, ignore=shutil.ignore_patterns("fmus", "*.csv"))
    info = json.loads((run / "run.json").read_text())
    info["scenario"]["description"] = HOSTILE_TITLE
    (run / "run.json").write_text(json.dumps(info))
    loaded = open_file(chromium_context, write_report(run, fps=10.0), ready=READY)
    page = loaded.page
    replay = page.frame_locator("#replay-frame")
    frame = next(f for f in page.frames if f != page.main_frame)
    # every section, filled
    for sid in SECTIONS:
        assert page.locator(f"section#{sid} h2").count() == 1
    assert page.locator(".unavailable").count() == 0
    # the hostile description is text, in the page and not run
    assert page.inner_text("#report-description") == HOSTILE_TITLE
    assert page.evaluate("window.__pwned === undefined") and frame.evaluate("window.__pwned === undefined")
    # the embedded replay renders a non-blank WebGL scene
    assert frame.evaluate("(() => { const c = viewer.renderer.getContext();"
                          " return c instanceof WebGLRenderingContext || c instanceof WebGL2RenderingContext; })()")
    page.locator("#replay-frame").scroll_into_view_if_needed()
    loaded.next_frames()
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(replay.locator("canvas").first.screenshot())).convert("RGB"))
    assert img.std() > 5.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    # an SVG figure's data vs results.npz: ‖ξ‖ of cf1 and cf6 at the path's vertices
    data = page.evaluate("window.niswarmReport.data")
    res = Results(run)
    t, xi = res.array("t"), np.linalg.norm(res.array("xi"), axis=-1)
    agents = list(res.array("agents"))
    geom = data["figures"]["fig-xi"]
    for agent in ("cf1", "cf6"):
        d = page.get_attribute(f'#fig-xi g[id="xi:{agent}"] path', "d")
        pts = np.array([float(v) for v in re.findall(r"-?\d+\.?\d*", d)]).reshape(-1, 2)
        assert len(pts) > 20
        tv = np.array([_invert(geom, x, y) for x, y in pts[:: max(1, len(pts) // 12)]])
        span = geom["axes"][0]["ylim"][1] - geom["axes"][0]["ylim"][0]
        ref = np.interp(tv[:, 0], t, xi[:, agents.index(agent)])
        np.testing.assert_allclose(tv[:, 1], ref, rtol=0, atol=2e-5 * span + 1e-3 * np.abs(np.gradient(ref)).max())
    # the time cursor: the page seeks the replay, the lines and dots follow
    page.evaluate("window.niswarmReport.setTime(12.0, true)")
    page.wait_for_function("Math.abs(document.getElementById('replay-frame').contentWindow.viewer.animator.actions[0].time"
                           " - 12.0) < 1e-6")
    # the paused replay reports 12 s back (after any message it sent while still playing)
    page.wait_for_function("Math.abs(window.niswarmReport.replayTime - 12.0) < 1e-6"
                           " && Math.abs(window.niswarmReport.time() - 12.0) < 1e-6")
    loaded.next_frames()
    x = float(page.get_attribute("#fig-err line.time-cursor", "x1"))
    assert _invert(data["figures"]["fig-err"], x, 0.0)[0] == pytest.approx(12.0, abs=1e-9)
    dots = page.evaluate("[...document.querySelectorAll('#fig-traj circle.agent-dot')]"
                         ".map(c => [parseFloat(c.getAttribute('cx')), parseFloat(c.getAttribute('cy'))])")
    geom = data["figures"]["fig-traj"]
    k = int(np.argmin(np.abs(t - 12.0)))
    xy = np.array([_invert(geom, *p) for p in dots])
    np.testing.assert_allclose(xy, res.array("y")[k, :, :2], rtol=0, atol=1e-3)
    assert page.locator("#fig-err line.event-mark").count() == 1  # the target event at 25 s
    # ...and the replay, once playing, drives the cursor
    page.locator("#replay-frame").scroll_into_view_if_needed()  # chromium pauses offscreen frames' animation
    page.click("#cursor-play")  # in the sticky bar: clicking it scrolls nothing
    page.wait_for_function("window.niswarmReport.replayTime !== null && window.niswarmReport.replayTime > 12.2")
    assert not math.isclose(page.evaluate("window.niswarmReport.time()"), 12.0)
    assert loaded.page_errors == [] and loaded.console_errors == []
    assert loaded.foreign_requests() == []
    # a hostile scenario *name* (a run.json no scenario validates: title, legends, figures)
    hostile = open_file(chromium_context, write_report(write_synthetic_run(tmp_path / "synthetic", n=401), fps=5.0),
                        ready=READY)
    assert hostile.page.inner_text("#report-title") == HOSTILE_TITLE
    assert hostile.page.evaluate("window.__pwned === undefined")
    assert hostile.page_errors == [] and hostile.foreign_requests() == []  # <img src=x> fetched nothing
