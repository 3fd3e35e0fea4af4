"""meshcat static replay: file content checks, then a real headless chromium from file://."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pytest
import umsgpack
from viz_browser import chromium_context, open_file, region  # noqa: F401
from viz_fixtures import HOSTILE_TITLE, di_run, quad_run  # noqa: F401

from niswarm.viz import load_recording, resample, write_meshcat_replay
from niswarm.viz._scene import trail_band_indices

READY = "window.niswarm !== undefined && viewer.animator.actions.length > 0"


def _commands(page: str) -> list[dict]:
    blobs = re.findall(r'__niswarmCommand\("([A-Za-z0-9+/=]*)"\)', page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


@pytest.fixture(scope="module")
def quad_html(quad_run: Path) -> Path:
    return write_meshcat_replay(load_recording(quad_run), quad_run / "replay-meshcat.html", fps=30.0)


def test_page_is_self_contained_and_escaped(quad_html: Path) -> None:
    page = quad_html.read_text(encoding="utf-8")
    assert "fetch(\"data:" not in page  # commands are decoded in order, synchronously
    assert "<two groups>" not in page and "<img" not in page
    assert "synthetic &lt;two groups&gt; &amp; co &lt;img src=x onerror=&quot;window.__pwned=1&quot;&gt;" in page
    assert not re.search(r"<script[^>]+src=|<link[^>]+href=", page)  # every script/style inline
    assert not list(quad_html.parent.glob("*.tmp"))


def test_animation_tracks_equal_resampled_results(quad_run: Path, quad_html: Path) -> None:
    rec = load_recording(quad_run)
    frames = resample(rec, fps=30.0)
    cmds = _commands(quad_html.read_text(encoding="utf-8"))
    anim = [c for c in cmds if c["type"] == "set_animation"]
    assert len(anim) == 1 and cmds[-1] is anim[0]  # applied last, after every object exists
    assert anim[0]["options"]["repetitions"] == float("inf")  # loops forever
    clips = {a["path"]: a["clip"] for a in anim[0]["animations"]}
    clip = clips["/meshcat/niswarm/agents/a2_cf3"]
    assert clip["fps"] == 30.0
    tracks = {t["name"]: t for t in clip["tracks"]}
    times = np.array([k["time"] for k in tracks[".position"]["keys"]])
    pos = np.array([k["value"] for k in tracks[".position"]["keys"]])
    xyzw = np.array([k["value"] for k in tracks[".quaternion"]["keys"]])
    # keys are frame numbers; values are packed as float32 (|y| < 10 m ⇒ < 1e-6 m rounding)
    np.testing.assert_allclose(times, np.arange(frames.t.shape[0]), rtol=0, atol=1e-4)
    np.testing.assert_allclose(pos, frames.y[:, 2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(xyzw, frames.q[:, 2][:, [1, 2, 3, 0]], rtol=0, atol=1e-6)
    target = {t["name"]: t for t in clips["/meshcat/niswarm/targets/t1_T2"]["tracks"]}
    np.testing.assert_allclose([k["value"] for k in target[".position"]["keys"]], frames.r[:, 1], rtol=0, atol=1e-6)


def test_level_run_has_no_attitude_track(di_run: Path, tmp_path: Path) -> None:
    html = write_meshcat_replay(load_recording(di_run), tmp_path / "r.html", fps=10.0)
    anim = [c for c in _commands(html.read_text(encoding="utf-8")) if c["type"] == "set_animation"][0]
    names = {t["name"] for a in anim["animations"] for t in a["clip"]["tracks"]}
    assert names == {".position"}


def test_fps_above_fifty_is_refused(quad_run: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="'fps' must be in \\(0, 50\\]"):
        write_meshcat_replay(load_recording(quad_run), tmp_path / "r.html", fps=60.0)


_PROBE = """(names) => names.map((n) => {
  const o = viewer.scene_tree.find(["meshcat", "niswarm", "agents", n]).object;
  const w = new MeshCat.THREE.Vector3(); o.getWorldPosition(w);
  const s = w.clone().project(viewer.camera);
  return { local: o.position.toArray(), quat: o.quaternion.toArray(), world: w.toArray(),
           screen: [(s.x + 1) / 2 * window.innerWidth, (1 - s.y) / 2 * window.innerHeight] };
})"""


_BANDS = ("""(n) => window.niswarm.trails[n].map((o) => [o.geometry.drawRange.start, o.geometry.drawRange.count,
  o.material.opacity, o.geometry.getAttribute("position") === """
"""window.niswarm.trails[n][0].geometry.getAttribute("position")])""")


@pytest.mark.browser
def test_replay_in_chromium(chromium_context, quad_run: Path, quad_html: Path, tmp_path: Path) -> None:  # noqa: F811
    rec = load_recording(quad_run)
    frames = resample(rec, fps=30.0)
    names = [f"a{i}_{a}" for i, a in enumerate(rec.agents)]
    loaded = open_file(chromium_context, quad_html, ready=READY)
    page = loaded.page
    assert page.evaluate("(() => { const c = viewer.renderer.getContext();"
                         " return c instanceof WebGLRenderingContext || c instanceof WebGL2RenderingContext; })()")
    shots, probes = {}, {}
    for t in (5.0, 12.0):  # both are 30 fps frame times and 10 ms sample times
        page.evaluate("(t) => window.niswarm.seek(t)", t)
        loaded.next_frames()
        shots[t] = loaded.screenshot(tmp_path / f"meshcat_t{t:g}.png")
        probes[t] = page.evaluate(_PROBE, names)
        assert page.inner_text("#niswarm-time").startswith(f"t = {t:.2f} s")
        # fading trail: band b of agent 0 draws frames [k - (b+1)P, k - bP] (P = 15 at 30 fps)
        bands = page.evaluate(_BANDS, names[0])
        expected = trail_band_indices(frames, int(round(t * 30)))
        assert [b[:2] for b in bands] == [[a, b - a + 1] for a, b in expected]
        np.testing.assert_allclose([b[2] for b in bands], 0.85 * (1 - np.arange(6) / 6), rtol=0, atol=1e-7)
        assert all(b[3] for b in bands)  # one shared position buffer per agent
        # scene graph vs results.npz: float32 keyframes and float32 clip time (≈1e-6 s at
        # ~1 m/s) bound the error far below 1e-4 m
        y_ref = np.array([[np.interp(t, rec.t, rec.y[:, i, j]) for j in range(3)] for i in range(rec.m)])
        local = np.array([p["local"] for p in probes[t]])
        np.testing.assert_allclose(local, y_ref, rtol=0, atol=1e-4)
        # meshcat's root is ENU (+Z up) inside three.js's y-up world: world = (x, z, -y)
        world = np.array([p["world"] for p in probes[t]])
        np.testing.assert_allclose(world, y_ref[:, [0, 2, 1]] * [1, 1, -1], rtol=0, atol=1e-4)
        k = int(round(t / 0.01))
        q_ref = rec.q[k]  # (w, x, y, z); three.js holds (x, y, z, w)
        quat = np.array([p["quat"] for p in probes[t]])
        dots = np.abs(np.sum(quat[:, [3, 0, 1, 2]] * q_ref, axis=-1))
        np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-5)
    assert loaded.page_errors == [] and loaded.console_errors == []
    assert loaded.foreign_requests() == []  # also: the hostile title's <img src=x> stayed text
    assert page.evaluate("window.__pwned === undefined")
    assert page.inner_text("#niswarm-hud .title") == HOSTILE_TITLE
    for t in probes:  # the camera frames every agent
        assert all(0 < p["screen"][0] < 1280 and 0 < p["screen"][1] < 720 for p in probes[t]), probes[t]
    img = shots[5.0]
    assert img.std() > 5.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # a rendered 3D scene
    x, y = probes[5.0][0]["screen"]
    near = region(img, x, y)
    # the drone of group 'alpha' (blue, (0, 114, 178)) is drawn where the scene graph puts it
    assert np.count_nonzero(near[..., 2] > near[..., 0] + 60) > 20
    moved = np.abs(region(shots[5.0], x, y) - region(shots[12.0], x, y)).mean()
    static = np.abs(shots[5.0][40:80, 560:720].astype(float) - shots[12.0][40:80, 560:720]).mean()
    assert moved > 10.0 and static < 0.5, (moved, static)
    loop = page.evaluate("viewer.animator.actions.map(a => [a.loop, a.repetitions])")
    assert loop and all(lp == 2201 and rep == float("inf") for lp, rep in loop)  # THREE.LoopRepeat, forever
    page.close()
