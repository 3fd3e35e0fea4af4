"""load_recording / resample against the arrays written by the synthetic fixture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import HOSTILE_TITLE, di_run, quad_run, synthetic_arrays  # noqa: F401

from niswarm.viz import RecordingError, frame_times, load_recording, resample


def test_load_round_trips_every_field(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    ref = synthetic_arrays()
    for key in ("t", "y", "e", "xi", "u", "r", "h", "c", "thrust"):
        np.testing.assert_array_equal(getattr(rec, key), ref[key])  # float64 in, float64 out: exact
    # q is renormalised; the fixture's quaternions are unit up to rounding
    np.testing.assert_allclose(rec.q, ref["q"], rtol=0, atol=1e-15)
    assert rec.agents == ("cf1", "cf2", "cf3", "cf4", "cf5")
    assert rec.group_names == ("alpha", "beta") and rec.targets == ("T1", "T2")
    assert rec.groups.tolist() == [0, 0, 0, 1, 1]
    assert rec.title == HOSTILE_TITLE
    assert not rec.y.flags.writeable and not rec.groups.flags.writeable


def test_group_centres_are_first_member_c(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    centres = rec.group_centres()
    np.testing.assert_array_equal(centres[:, 0], rec.c[:, 0])
    np.testing.assert_array_equal(centres[:, 1], rec.c[:, 3])


def test_title_falls_back_to_directory_name(di_run: Path) -> None:
    rec = load_recording(di_run)
    assert rec.title == di_run.name and rec.q is None and rec.thrust is None
    (di_run / "run.json").write_text("not json", encoding="utf-8")
    assert load_recording(di_run).title == di_run.name


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda a: a.pop("xi"), "lacks required field"),
        (lambda a: a.update(y=a["y"][:, :, :2]), "'y' in .* must have shape \\(4001, 5, 3\\)"),
        (lambda a: a.update(t=a["t"][::-1].copy()), "'t' in .* strictly increasing"),
        (lambda a: a.update(groups=np.array([0, 0, 0, 0, 0])), "group 1 has none"),
        (lambda a: a.update(groups=np.array([0, 0, 2, 1, 1])), "'groups' in .* must index"),
        (lambda a: a.update(agents=a["agents"].astype("S")), "'agents' in .* unicode"),
        (lambda a: a["e"].__setitem__((17, 1, 2), np.nan), "'e' in .* finite \\(first bad sample index 17\\)"),
        (lambda a: a.update(q=np.zeros((4001, 5, 4))), "'q' in .* nonzero"),
    ],
)
def test_contract_breaches_name_field_and_file(tmp_path: Path, mutate, message: str) -> None:
    arrays = synthetic_arrays()
    mutate(arrays)
    np.savez(tmp_path / "results.npz", **arrays)
    with pytest.raises(RecordingError, match=message):
        load_recording(tmp_path)


def test_missing_results_is_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no results.npz"):
        load_recording(tmp_path)


def test_frame_times_integer_clock_and_end() -> None:
    times = frame_times(0.0, 40.0, fps=30.0)
    assert times.shape == (1201,) and times[-1] == 40.0
    np.testing.assert_allclose(np.diff(times), 1.0 / 30.0, rtol=0, atol=1e-12)
    odd = frame_times(0.0, 1.01, fps=10.0)  # 0, 0.1, ..., 1.0 then the true end
    assert odd.shape == (12,) and odd[-1] == 1.01
    with pytest.raises(ValueError, match="'fps' must be in \\(0, 50\\]"):
        frame_times(0.0, 1.0, fps=60.0)


def test_resample_hits_samples_exactly_on_grid(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    frames = resample(rec, fps=25.0)  # 25 fps on 10 ms samples: every 4th sample
    assert frames.t.shape == (1001,)
    # interpolation weight is 0 or rounding-small at coinciding times: 1e-12 m
    np.testing.assert_allclose(frames.y, rec.y[::4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(frames.r, rec.r[::4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(frames.centres, rec.group_centres()[::4], rtol=0, atol=1e-12)
    np.testing.assert_allclose(frames.q, rec.q[::4], rtol=0, atol=1e-12)


def test_resample_between_samples_is_linear(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    frames = resample(rec, fps=30.0)
    k = 100  # t = 10/3 s lies 1/3 of the way from sample 333 to 334
    w = (frames.t[k] - rec.t[333]) / (rec.t[334] - rec.t[333])
    np.testing.assert_allclose(frames.y[k], (1 - w) * rec.y[333] + w * rec.y[334], rtol=0, atol=1e-12)


def test_quaternion_resampling_is_sign_continuous(tmp_path: Path) -> None:
    arrays = synthetic_arrays()
    q = arrays["q"].copy()
    arrays["q"][1::2] *= -1.0  # same attitudes, alternating sign: naive lerp would cancel to ~0
    np.savez(tmp_path / "results.npz", **arrays)
    frames = resample(load_recording(tmp_path), fps=50.0)
    dots = np.abs(np.sum(frames.q * q[::2], axis=-1))
    np.testing.assert_allclose(dots, 1.0, rtol=0, atol=1e-12)  # |<q, q_ref>| = 1 ⇔ same rotation


def test_has_attitude(quad_run: Path, di_run: Path, tmp_path: Path) -> None:
    assert load_recording(quad_run).has_attitude and not load_recording(di_run).has_attitude
    arrays = synthetic_arrays(quadcopter=False)
    arrays["q"] = np.broadcast_to([1.0, 0.0, 0.0, 0.0], (4001, 5, 4))  # what a double-integrator FMU reports
    np.savez(tmp_path / "results.npz", **arrays)
    assert not load_recording(tmp_path).has_attitude


def test_level_attitude_without_q(di_run: Path) -> None:
    frames = resample(load_recording(di_run), fps=10.0)
    np.testing.assert_array_equal(frames.q[..., 0], 1.0)
    np.testing.assert_array_equal(frames.q[..., 1:], 0.0)
