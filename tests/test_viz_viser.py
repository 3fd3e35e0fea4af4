"""viser static replay: embedded recording checks, then a real headless chromium from file://."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import msgspec
import numpy as np
import pytest
import zstandard
from viz_browser import THREE_HOOK, chromium_context, open_file, region  # noqa: F401
from viz_fixtures import HOSTILE_TITLE, quad_run  # noqa: F401

from niswarm.viz import load_recording, quadcopter_mesh, write_viser_replay

READY = ("window.__niswarmThree && window.__niswarmThree.scenes.length > 0 && window.__niswarmThree.camera"
         " && document.querySelector('input.mantine-NumberInput-input') !== null")


@pytest.fixture(scope="module")
def quad_html(quad_run: Path) -> Path:
    return write_viser_replay(load_recording(quad_run), quad_run / "replay-viser.html", fps=30.0)


def _recording(page: str) -> dict:
    """Decode window.__VISER_EMBED_DATA__: [u64 size][zstd([u64 n][msgpack n bytes][buffers])]."""
    b64 = re.search(r'window\.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', page).group(1)
    raw = base64.b64decode(b64)
    inner = zstandard.ZstdDecompressor().decompress(raw[8:], max_output_size=int.from_bytes(raw[:8], "little"))
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + n])


def test_page_embeds_one_recording_and_escapes_names(quad_html: Path) -> None:
    page = quad_html.read_text(encoding="utf-8")
    assert page.count("window.__VISER_EMBED_DATA__=") == 1
    assert "<two groups>" not in page and "<img" not in page
    assert "synthetic &lt;two groups&gt; &amp; co &lt;img src=x onerror=&quot;window.__pwned=1&quot;&gt;" in page
    rec = _recording(page)
    assert rec["viserVersion"] == __import__("viser").__version__
    # 40 s of frames at 30 fps, one sleep per frame (1201 frames) — seconds, summed floats
    assert abs(rec["durationSeconds"] - (40.0 + 1.0 / 30.0)) < 1e-9
    kinds = {m[1]["type"] for m in rec["messages"]}
    assert not any("Glb" in k or "Draco" in k for k in kinds)  # no asset that could hit the network
    assert "MeshMessage" in kinds and "LineSegmentsMessage" in kinds and "GridMessage" in kinds


# Every drone mesh (matched by vertex count) with its pose relative to viser's world root
# (the ancestor with zero translation that rotates ENU +z onto three.js +y).
_PROBE = ("""(nv) => {
  const T = window.__niswarmThree; const out = [];
  for (const s of T.scenes) s.traverse((o) => {
    if (!o.isMesh || o.geometry.attributes.position.count !== nv) return;
    let root = null;
    for (let a = o.parent; a; a = a.parent) if (a.position.lengthSq() === 0 && Math.abs(a.quaternion.w) < """
"""0.999999) root = a;
    const w = o.getWorldPosition(o.position.clone());
    const rq = root.getWorldQuaternion(o.quaternion.clone()).invert();
    const q = rq.clone().multiply(o.getWorldQuaternion(o.quaternion.clone()));
    const up = o.position.clone().set(0, 0, 1).applyQuaternion(rq.clone().invert());
    const n = w.clone().project(T.camera);
    const r = T.renderers[0].domElement.getBoundingClientRect();
    out.push({ enu: w.clone().applyQuaternion(rq).toArray(), wxyz: [q.w, q.x, q.y, q.z], up: up.toArray(),
               screen: [r.left + (n.x + 1) / 2 * r.width, r.top + (1 - n.y) / 2 * r.height] });
  });
  return out;
}""")

_SETTLED = (
    """([nv, ref, tol]) => {
  const got = ("""
    + _PROBE
    + """)(nv);
  return got.length === ref.length && ref.every((p) => got.some((g) => """
    """Math.hypot(g.enu[0] - p[0], g.enu[1] - p[1], g.enu[2] - p[2]) < tol));
}"""
)


def _match(got: list[dict], ref: np.ndarray) -> list[dict]:
    """Order the probed drones like ``ref`` (nearest position; drones share a mesh)."""
    pos = np.array([g["enu"] for g in got])
    return [got[int(np.argmin(np.linalg.norm(pos - p, axis=1)))] for p in ref]


@pytest.mark.browser
def test_replay_in_chromium(chromium_context, quad_run: Path, quad_html: Path, tmp_path: Path) -> None:  # noqa: F811
    rec = load_recording(quad_run)
    nv = int(quadcopter_mesh().vertices.shape[0])
    chromium_context.add_init_script(THREE_HOOK)
    loaded = open_file(chromium_context, quad_html, ready=READY)
    page = loaded.page
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")  # 'software WebGL'
    time_input = page.locator("input.mantine-NumberInput-input")
    shots, probes = {}, {}
    for t in (5.0, 12.0):  # 30 fps frame times and 10 ms sample times
        k = int(round(t / 0.01))
        y_ref = rec.y[k]
        # seek half a frame past t: the frame at t is then the newest applied message
        time_input.fill(f"{t + 1.0 / 60.0:.4f}")
        # wait until the scene graph holds frame t; positions travel as float64 (1e-6 m is loose)
        page.wait_for_function(_SETTLED, arg=[nv, y_ref.tolist(), 1e-6], timeout=30_000)
        loaded.next_frames()
        shots[t] = loaded.screenshot(tmp_path / f"viser_t{t:g}.png")
        probes[t] = _match(page.evaluate(_PROBE, nv), y_ref)
        np.testing.assert_allclose([p["enu"] for p in probes[t]], y_ref, rtol=0, atol=1e-6)
        dots = np.abs(np.sum(np.array([p["wxyz"] for p in probes[t]]) * rec.q[k], axis=-1))
        np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-6)  # same attitude (q ≡ -q)
        np.testing.assert_allclose([p["up"] for p in probes[t]], [[0.0, 1.0, 0.0]] * rec.m, atol=1e-12)
        assert time_input.input_value() == f"{t:.1f}"  # the playback bar's time readout
    assert loaded.page_errors == [] and loaded.console_errors == []
    assert loaded.foreign_requests() == []  # also: the hostile title's <img src=x> stayed text
    assert page.evaluate("window.__pwned === undefined")
    assert page.inner_text("#niswarm-legend").splitlines()[0] == HOSTILE_TITLE
    for t in probes:  # the camera frames every agent (canvas ends above the playback bar)
        assert all(0 < p["screen"][0] < 1280 and 0 < p["screen"][1] < 680 for p in probes[t]), probes[t]
    img = shots[5.0]
    assert img.std() > 5.0 and len(np.unique(img.reshape(-1, 3), axis=0)) > 200  # a rendered 3D scene
    x, y = probes[5.0][0]["screen"]
    near = region(img, x, y)
    assert np.count_nonzero(near[..., 2] > near[..., 0] + 60) > 20  # the blue 'alpha' drone is there
    moved = np.abs(region(shots[5.0], x, y) - region(shots[12.0], x, y)).mean()
    static = np.abs(shots[5.0][20:60, 560:720].astype(float) - shots[12.0][20:60, 560:720]).mean()
    assert moved > 10.0 and static < 0.5, (moved, static)
    page.close()
