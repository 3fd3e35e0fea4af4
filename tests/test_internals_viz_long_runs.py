"""Long runs in bounded post-processing: the replays' frame budget, the figures' min/max
envelope, ``results.npz`` read by rows; and that runs under the budgets are drawn as before."""

from __future__ import annotations

import hashlib
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import di_run, quad_run, synthetic_arrays, write_synthetic_run  # noqa: F401

from niswarm.orchestrator.results import RecordingError, RecordingRows
from niswarm.viz import (
    FRAME_BUDGET,
    PLOT_ROWS,
    frame_times,
    load_recording,
    plot_recording,
    replay_fps,
    replay_recording,
    resample,
)
from niswarm.viz._envelope import envelope_rows, plot_rows

LONG_N = 60_001  # 600 s at h = 0.01 s: over the plot threshold, and 18,001 frames at 30 fps
FAILS_AT = 250.0  # cf2 fails [s]


@pytest.fixture(scope="module")
def long_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 600 s synthetic run (5 agents) with a spike in cf3's error at t = 321.37 s and cf2
    failing at 250 s."""
    directory = tmp_path_factory.mktemp("long")
    arrays = synthetic_arrays(n=LONG_N)
    k = int(round(321.37 / 0.01))
    arrays["e"][k, 2] = [0.0, 0.0, 7.5]  # one sample: only an envelope keeps it
    arrays["e"][k + 1, 2] = [0.0, 0.0, 1e-9]  # and the smallest error next to it
    arrays["failed_at"] = np.array([np.nan, FAILS_AT, np.nan, np.nan, np.nan])
    np.savez(directory / "results.npz", **arrays)
    (directory / "run.json").write_text('{"scenario": {"name": "long"}, "status": "completed"}', encoding="utf-8")
    return directory


# ------------------------------------------------------------------ frame budget
@pytest.mark.parametrize("seconds", [40.0, 599.9, 600.0, 10_000.0, 100_000.0, 1e6])
@pytest.mark.parametrize("fps", [50.0, 30.0, 0.5])
def test_frames_fit_the_budget_and_cover_the_run(seconds: float, fps: float) -> None:
    t0, t1 = 3.0, 3.0 + seconds
    used = replay_fps(t0, t1, fps=fps)
    times = frame_times(t0, t1, fps=used)
    assert times.shape[0] <= FRAME_BUDGET
    assert times[0] == t0 and times[-1] == t1
    if frame_times(t0, t1, fps=fps).shape[0] <= FRAME_BUDGET:
        assert used == fps  # under the budget: the asked rate, exactly
    else:
        assert used < fps and times.shape[0] >= FRAME_BUDGET - 2  # the budget is used, not wasted
        assert np.allclose(np.diff(times)[:-1], 1.0 / used, rtol=1e-9)


def test_frame_rate_is_refused_out_of_range() -> None:
    with pytest.raises(ValueError, match=r"'fps' must be in \(0, 50\]"):
        replay_fps(0.0, 10.0, fps=51.0)
    with pytest.raises(ValueError, match="'budget' must be >= 3"):
        replay_fps(0.0, 10.0, fps=30.0, budget=2)


def test_long_replay_reads_only_the_frames_rows(long_run: Path) -> None:
    """resample of the rows read equals resample of the whole recording (same frames, same
    interpolation pairs), at the lowered rate."""
    whole = load_recording(long_run)
    part = replay_recording(long_run, fps=30.0)
    assert part.n <= 2 * FRAME_BUDGET + 2 and part.n < whole.n / 1.5
    a, b = resample(part, fps=30.0), resample(whole, fps=30.0)
    assert a.fps == b.fps == (FRAME_BUDGET - 2) / (whole.t[-1] - whole.t[0])
    assert a.t.shape[0] <= FRAME_BUDGET and a.t[0] == whole.t[0] and a.t[-1] == whole.t[-1]
    for key in ("t", "y", "r", "centres"):  # y: the fallen cf2 on the ground in both
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)
    # the attitudes: the same rotations (a quaternion's sign follows the samples read)
    dots = np.abs(np.sum(a.q * b.q, axis=-1))
    np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-12)


def test_short_replay_reads_the_whole_recording(quad_run: Path) -> None:
    whole, part = load_recording(quad_run), replay_recording(quad_run, fps=30.0)
    assert part.n == whole.n
    for key in ("t", "y", "e", "xi", "u", "r", "h", "c", "q", "thrust"):
        np.testing.assert_array_equal(getattr(part, key), getattr(whole, key), err_msg=key)


# The frames of the synthetic quadcopter run at 30 fps as main's code made them (before
# the frame budget existed): sha256 over t, y, q, r, centres.
_FRAMES_BEFORE = "1fa3ca742f5803bc57f2c7e2ff15c0a1d16a5d65ad4450e15f3f262776c645b1"


def test_under_budget_frames_are_the_ones_made_before(quad_run: Path) -> None:
    frames = resample(replay_recording(quad_run, fps=30.0), fps=30.0)
    digest = hashlib.sha256()
    for array in (frames.t, frames.y, frames.q, frames.r, frames.centres):
        digest.update(array.tobytes())
    assert frames.fps == 30.0 and digest.hexdigest() == _FRAMES_BEFORE


def test_pages_state_the_lowered_rate(long_run: Path, quad_run: Path) -> None:
    from niswarm.viz._meshcat_replay import meshcat_html
    from niswarm.viz._viser_replay import viser_html

    part = replay_recording(long_run, fps=30.0)
    rate = f"{(FRAME_BUDGET - 2) / (part.t[-1] - part.t[0]):.3g} frames/s (asked 30)"
    for page in (meshcat_html(part, fps=30.0), viser_html(part, fps=30.0)):
        assert 'id="niswarm-sampling"' in page and rate in page and f"{FRAME_BUDGET:,} frames" in page
    short = load_recording(quad_run)
    assert 'id="niswarm-sampling"' not in meshcat_html(short, fps=30.0)
    assert 'id="niswarm-sampling"' not in viser_html(short, fps=30.0)


def test_replay_command_prints_the_rate(long_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from niswarm.orchestrator.cli import main

    assert main(["replay", str(long_run), "--backend", "meshcat", "--out", str(tmp_path / "r.html")]) == 0
    out = capsys.readouterr().out
    assert f"frames at {(FRAME_BUDGET - 2) / 600.0:.3g} frames/s (asked 30): a replay holds at most 18,000" in out


def test_replay_note_is_empty_under_the_budget(long_run: Path, quad_run: Path) -> None:
    from niswarm.viz import replay_note

    assert replay_note(quad_run) == "" and replay_note(long_run, fps=10.0) == ""  # 6,001 frames at 10 fps
    note = replay_note(long_run)  # 600 s at (18,000 - 2) / 600 = 29.997 frames/s
    assert re.fullmatch(r"1[78],\d{3} frames at 30 frames/s \(asked 30\): a replay holds at most 18,000 frames", note)


# ------------------------------------------------------------------ envelope
def test_envelope_keeps_every_bins_extremes() -> None:
    rng = np.random.default_rng(3)
    values = rng.normal(size=(10_007, 3))
    values[4321, 1] = 40.0
    values[77, 2] = -40.0
    rows = envelope_rows(values, per_bin=100)
    assert np.all(np.diff(rows) > 0) and rows.size <= 2 * 3 * 101
    for j in range(3):
        assert values[rows, j].max() == values[:, j].max() and values[rows, j].min() == values[:, j].min()
        for start in range(0, values.shape[0], 100):  # every bin, the short last one included
            inside = rows[(rows >= start) & (rows < start + 100)]
            assert values[inside, j].max() == values[start:start + 100, j].max()
            assert values[inside, j].min() == values[start:start + 100, j].min()
    with pytest.raises(ValueError, match="'per_bin' must be >= 1"):
        envelope_rows(values, per_bin=0)


def test_long_figures_keep_the_exact_extremes(long_run: Path) -> None:
    whole = load_recording(long_run)
    part = plot_recording(long_run)
    assert part.n <= PLOT_ROWS < whole.n
    assert part.t[0] == whole.t[0] and part.t[-1] == whole.t[-1]
    for field in ("e", "xi"):
        for i in range(whole.m):
            alive = whole.t < FAILS_AT if i == 1 else slice(None)
            full = np.linalg.norm(getattr(whole, field), axis=-1)[alive, i]
            kept = np.linalg.norm(getattr(part, field), axis=-1)[part.t < FAILS_AT if i == 1 else slice(None), i]
            assert kept.max() == full.max() and kept.min() == full.min(), (field, i)
    assert np.linalg.norm(part.e[:, 2], axis=-1).max() == 7.5  # the one-sample spike
    for d in range(2):  # the trajectories' extent
        assert part.y[..., d].max() == whole.y[..., d].max() and part.y[..., d].min() == whole.y[..., d].min()
    last_alive = whole.t[whole.t < FAILS_AT][-1]
    assert last_alive in part.t  # the failed agent's line ends where it did


def test_plot_rows_stay_within_the_budget(long_run: Path) -> None:
    rows = plot_rows(RecordingRows(long_run), budget=2_000)
    assert rows.size <= 2_000 and rows[0] == 0 and rows[-1] == LONG_N - 1


def test_short_figures_use_every_sample(quad_run: Path) -> None:
    whole, part = load_recording(quad_run), plot_recording(quad_run)
    for key in ("t", "y", "e", "xi", "r"):
        np.testing.assert_array_equal(getattr(part, key), getattr(whole, key), err_msg=key)


# ------------------------------------------------------------------ reading by rows
def test_rows_read_equal_the_whole_arrays(long_run: Path) -> None:
    rows, whole = RecordingRows(long_run), load_recording(long_run)
    pick = [0, 5, 17_000, 42_424, LONG_N - 1]
    part = rows.take(pick)
    for key in ("t", "y", "e", "xi", "u", "r", "h", "c", "thrust"):
        np.testing.assert_array_equal(getattr(part, key), getattr(whole, key)[pick], err_msg=key)
    np.testing.assert_array_equal(part.q, whole.q[pick])  # normalised the same way
    np.testing.assert_array_equal(part.failed_at, whole.failed_at)
    assert part.title == "long" and part.agents == whole.agents
    chunks = list(rows.chunks(("y",), rows=7_000))
    np.testing.assert_array_equal(np.concatenate([c["y"] for _, c in chunks]), whole.y)
    assert [s for s, _ in chunks] == list(range(0, LONG_N, 7_000))


def test_rows_read_are_validated(tmp_path: Path) -> None:
    arrays = synthetic_arrays(n=500)
    arrays["y"][321, 1, 0] = np.nan
    arrays["t"][400] = arrays["t"][399]
    np.savez(tmp_path / "results.npz", **arrays)
    rows = RecordingRows(tmp_path)
    with pytest.raises(RecordingError, match=r"'y' in .* must be finite \(first bad sample index 321\)"):
        rows.take([0, 321, 499])
    with pytest.raises(RecordingError, match="'t' in .* must be strictly increasing"):
        list(rows.times(rows=128))
    rows.take([0, 499])  # the rows read are fine


def test_a_compressed_archive_is_read_whole(tmp_path: Path) -> None:
    directory = write_synthetic_run(tmp_path / "run", n=300)
    arrays = dict(np.load(directory / "results.npz"))
    np.savez_compressed(directory / "results.npz", **arrays)
    with zipfile.ZipFile(directory / "results.npz") as archive:
        assert archive.getinfo("y.npy").compress_type == zipfile.ZIP_DEFLATED
    with pytest.raises(RecordingError, match="stored compressed"):
        RecordingRows(directory)
    np.testing.assert_array_equal(replay_recording(directory).y, load_recording(directory).y)
    np.testing.assert_array_equal(plot_recording(directory).e, load_recording(directory).e)


def test_a_broken_archive_names_the_field(tmp_path: Path) -> None:
    arrays = synthetic_arrays(n=300)
    arrays["e"] = arrays["e"][:, :3]
    np.savez(tmp_path / "results.npz", **arrays)
    with pytest.raises(RecordingError, match=r"'e' in .* must have shape \(300, 5, 3\)"):
        RecordingRows(tmp_path)


# ------------------------------------------------------------------ the report
_SEGMENTS = [{"t_start": 0.0, "t_end": 123.45}, {"t_start": 123.45, "t_end": 321.37},
             {"t_start": 321.37, "t_end": 600.0}]
_THRESHOLDS = [0.5, 0.05, 0.01, 1e-6]


def test_report_tables_of_a_long_run_are_those_of_the_whole_recording(long_run: Path) -> None:
    """The per-group-and-segment peaks and settle times from the rows read equal those
    from every sample (segment edges off the sample grid, one on the spike)."""
    from niswarm.viz._envelope import report_recording
    from niswarm.viz._report import _group_segment_rows

    metrics = {"segments": _SEGMENTS, "thresholds_m": _THRESHOLDS}
    part = report_recording(long_run, metrics)
    whole = load_recording(long_run)
    assert part.n <= PLOT_ROWS + 100 < whole.n
    table = _group_segment_rows(part, _SEGMENTS, _THRESHOLDS)
    assert table == _group_segment_rows(whole, _SEGMENTS, _THRESHOLDS)
    assert table.count("<tr") == 2 * len(_SEGMENTS) and ">7.5<" in table  # the spike is a peak


def test_report_cursor_data_stay_bounded(long_run: Path) -> None:
    from niswarm.viz._report import _TRAJ_POINTS, _traj_data

    data = _traj_data(load_recording(long_run))
    assert len(data["t"]) <= _TRAJ_POINTS and data["t"][0] == 0.0 and data["t"][-1] == 600.0
    assert len(data["xy"]) == len(data["t"]) and len(data["xy"][0]) == 5
