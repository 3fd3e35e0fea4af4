"""The live viewer: state changes through its own API, the served page in chromium."""

from __future__ import annotations

import threading
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from viz_browser import THREE_HOOK, chromium_context  # noqa: F401
from viz_fixtures import HOSTILE_TITLE, quad_run  # noqa: F401

from niswarm.viz import LiveViewer, load_recording, quadcopter_mesh, serve_live


@pytest.fixture(scope="module")
def viewer(quad_run: Path) -> Iterator[LiveViewer]:
    live = LiveViewer(load_recording(quad_run), host="127.0.0.1", port=0, fps=25.0)
    try:
        yield live
    finally:
        live.close()


def test_serves_the_viser_client_on_localhost(viewer: LiveViewer) -> None:
    assert viewer.url.startswith("http://127.0.0.1:")
    with urllib.request.urlopen(viewer.url, timeout=10) as resp:
        assert resp.status == 200 and b"<html" in resp.read(4096).lower()


def test_seek_poses_every_node(viewer: LiveViewer) -> None:
    rec = viewer.recording
    viewer.seek(12.0)  # 25 fps: frame 300; 10 ms samples: index 1200
    assert viewer.frame == 300 and viewer.slider.value == pytest.approx(12.0, abs=1e-12)
    for i, h in enumerate(viewer.handles.agents):
        np.testing.assert_allclose(h.position, rec.y[1200, i], rtol=0, atol=1e-12)
        assert abs(abs(float(np.dot(h.wxyz, rec.q[1200, i]))) - 1.0) < 1e-12
    for k, h in enumerate(viewer.handles.targets):
        np.testing.assert_allclose(h.position, rec.r[1200, k], rtol=0, atol=1e-12)


def test_slider_drag_seeks_and_step_loops(viewer: LiveViewer) -> None:
    viewer.slider.value = 4.0  # as if the user dragged it
    assert viewer.frame == 100
    viewer.set_playing(True)
    viewer.step()
    assert viewer.frame == 101
    viewer.seek(viewer.frames.t[-1])
    viewer.loop.value = True
    viewer.step()
    assert viewer.frame == 0  # wrapped
    viewer.seek(viewer.frames.t[-1])
    viewer.loop.value = False
    viewer.step()
    assert viewer.frame == viewer.frames.t.shape[0] - 1 and not viewer.playing
    assert viewer.play_button.label == "play"
    viewer.loop.value = True


def test_group_toggle_hides_the_group(viewer: LiveViewer) -> None:
    viewer.group_toggles[1].value = False  # as if the user unticked 'beta'
    assert viewer.handles.groups[1].visible is False and viewer.handles.groups[0].visible is True
    viewer.set_group_visible(1, True)
    assert viewer.handles.groups[1].visible is True and viewer.group_toggles[1].value is True


def test_serve_live_returns_when_stopped(quad_run: Path, capsys) -> None:
    stop = threading.Event()
    stop.set()
    serve_live(load_recording(quad_run), host="127.0.0.1", port=0, fps=5.0, stop=stop)
    assert f"niswarm view: {HOSTILE_TITLE} at http://127.0.0.1:" in capsys.readouterr().out


_VISIBLE_DRONES = """(nv) => {
  let n = 0;
  for (const s of window.__niswarmThree.scenes) s.traverse((o) => {
    if (!o.isMesh || o.geometry.attributes.position.count !== nv) return;
    for (let a = o; a; a = a.parent) if (!a.visible) return;
    n += 1;
  });
  return n;
}"""


@pytest.mark.browser
def test_live_page_in_chromium(chromium_context, viewer: LiveViewer) -> None:  # noqa: F811
    nv = int(quadcopter_mesh().vertices.shape[0])
    chromium_context.add_init_script(THREE_HOOK)
    viewer.set_group_visible(0, True)
    viewer.set_group_visible(1, True)
    page = chromium_context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(viewer.url)
    page.wait_for_function(f"window.__niswarmThree && ({_VISIBLE_DRONES})({nv}) === 5", timeout=60_000)
    for label in ("time [s]", viewer.play_button.label, "speed", "loop", "alpha", "beta"):
        assert page.get_by_text(label, exact=True).count() >= 1, label
    viewer.set_group_visible(0, False)  # 'alpha' holds 3 of the 5 drones
    page.wait_for_function(f"({_VISIBLE_DRONES})({nv}) === 2", timeout=30_000)
    viewer.set_group_visible(0, True)
    assert errors == []
    page.close()
