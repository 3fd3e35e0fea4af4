"""Scene layout: the camera frames every position of the run; grid and names."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from viz_fixtures import quad_run  # noqa: F401

from niswarm.viz import load_recording, resample
from niswarm.viz._scene import CAMERA_FOV, grid_lines, layout_for, safe_names, trail_band_indices


def test_camera_sees_every_position(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    lay = layout_for(rec, aspect=16 / 9)
    fwd = (lay.look_at - lay.camera) / np.linalg.norm(lay.look_at - lay.camera)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    pts = np.concatenate([rec.y.reshape(-1, 3), rec.r.reshape(-1, 3)]) - lay.camera  # every sample
    depth = pts @ fwd
    assert np.all(depth > 0)  # all in front of the camera
    tan_v = math.tan(CAMERA_FOV / 2)
    # independent pinhole check, every sample (the layout used every 10th): inside the frustum
    assert np.max(np.abs(pts @ up) / depth) < tan_v
    assert np.max(np.abs(pts @ right) / depth) < tan_v * 16 / 9
    assert up[2] > 0 and fwd[2] < 0  # +z up, looking down onto the swarm


def test_grid_covers_the_run_in_whole_metres(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    lay = layout_for(rec)
    seg = grid_lines(lay)
    lo, hi = seg.min(axis=0), seg.max(axis=0)
    xy = rec.y[..., :2].reshape(-1, 2)
    assert np.all(lo[:2] <= xy.min(axis=0)) and np.all(hi[:2] >= xy.max(axis=0))
    assert np.all(seg[:, 2] == 0.0)
    np.testing.assert_array_equal(seg[:, :2] % 1.0, 0.0)  # lines on whole metres (centre rounded)


def test_safe_names_are_unique_path_components() -> None:
    names = safe_names(("cf/1", "cf 1", "<b>", ""), prefix="a")
    assert names == ("a0_cf_1", "a1_cf_1", "a2__b_", "a3_a")
    assert all(n.replace("_", "").replace("-", "").isalnum() for n in names)


def test_trail_bands_tile_the_last_three_seconds(quad_run: Path) -> None:
    frames = resample(load_recording(quad_run), fps=30.0)
    bands = trail_band_indices(frames, 500)  # 3 s at 30 fps in 6 bands of 15 frames
    assert bands[0] == (485, 500) and bands[-1] == (410, 425)
    assert all(a[0] == b[1] for a, b in zip(bands, bands[1:]))  # contiguous, newest first
    assert trail_band_indices(frames, 3)[0] == (0, 3) and trail_band_indices(frames, 3)[1] == (0, 0)
