"""Playback: a :class:`~niswarm.orchestrator.results.Recording` resampled on a uniform clock."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from niswarm.orchestrator.results import Recording, RecordingError, RecordingRows, load_recording, open_rows

__all__ = ["RecordingError", "Recording", "Frames", "load_recording", "resample", "frame_times", "frame_count",
           "replay_fps", "replay_recording", "budget_note", "replay_note", "FRAME_BUDGET"]

MAX_FPS = 50.0
# Frames of one replay at most: 10 minutes of a run at 30 frames/s.  A replay page grows
# by about 0.5 kB per frame and agent (exp1, 4 agents: ~9 MB at the budget), and a
# browser plays a page of that size smoothly; a longer run is sampled at a lower rate.
FRAME_BUDGET = 18_000


@dataclass(frozen=True, slots=True, eq=False)  # holds arrays: compare fields explicitly
class Frames:
    """A recording resampled on a uniform playback clock.

    t: (k,) [s] (t[0] = first sample, step 1/fps, last frame = last sample);
    y: (k, m, 3) [m]; q: (k, m, 4) unit (w, x, y, z); r: (k, τ, 3) [m];
    centres: (k, p, 3) [m].
    """

    fps: float
    t: NDArray[np.float64]
    y: NDArray[np.float64]
    q: NDArray[np.float64]
    r: NDArray[np.float64]
    centres: NDArray[np.float64]


def _check_span(t0: float, t1: float, fps: float) -> int:
    """The last grid index K of :func:`frame_times` (after checking its arguments)."""
    if not (math.isfinite(fps) and 0.0 < fps <= MAX_FPS):
        raise ValueError(f"'fps' must be in (0, {MAX_FPS:g}] (got {fps!r})")
    if not t1 > t0:
        raise ValueError(f"'t1' must be > 't0' (got t0={t0!r}, t1={t1!r})")
    return math.floor((t1 - t0) * fps + 1e-9)


def frame_count(t0: float, t1: float, *, fps: float) -> int:
    """How many times :func:`frame_times` returns (without making them)."""
    k_last = _check_span(t0, t1, fps)
    return k_last + 1 + int(t1 - (t0 + float(k_last) / fps) > 1e-9 * max(1.0, abs(t1)))


def replay_fps(t0: float, t1: float, *, fps: float, budget: int = FRAME_BUDGET) -> float:
    """The frame rate a replay of [t0, t1] samples: ``fps``, or, when that would make more
    than ``budget`` frames, the rate (budget - 2) / (t1 - t0) that fits the whole run in
    at most ``budget`` frames (the last frame still at t1)."""
    if budget < 3:
        raise ValueError(f"'budget' must be >= 3 (got {budget})")
    if frame_count(t0, t1, fps=fps) <= budget:
        return float(fps)
    return (budget - 2) / (t1 - t0)


def frame_times(t0: float, t1: float, *, fps: float) -> NDArray[np.float64]:
    """Uniform playback times t0 + k/fps for k = 0..K, plus t1 if not on the grid [s]."""
    k_last = _check_span(t0, t1, fps)
    times = t0 + np.arange(k_last + 1, dtype=np.float64) / fps
    if t1 - times[-1] > 1e-9 * max(1.0, abs(t1)):
        times = np.append(times, t1)
    times[-1] = min(times[-1], t1)
    return times


def _interp(t_new: NDArray[np.float64], t: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Linear interpolation of x (n, ...) along axis 0 onto t_new."""
    flat = x.reshape(x.shape[0], -1)
    cols = [np.interp(t_new, t, flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, axis=-1).reshape((t_new.shape[0], *x.shape[1:]))


def _interp_quaternions(
    t_new: NDArray[np.float64], t: NDArray[np.float64], q: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Normalised linear interpolation (nlerp) of (n, m, 4) quaternions, sign-continuous."""
    signs = np.ones(q.shape[:-1])
    signs[1:] = np.where(np.sum(q[1:] * q[:-1], axis=-1) < 0.0, -1.0, 1.0)
    out = _interp(t_new, t, q * np.cumprod(signs, axis=0)[..., None])
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def resample(recording: Recording, *, fps: float = 30.0) -> Frames:
    """Resample positions, attitudes, targets and group centres to ``fps`` ≤ 50 frames/s,
    or fewer when ``fps`` would make more than :data:`FRAME_BUDGET` frames
    (:func:`replay_fps`; ``Frames.fps`` is the rate used).

    Linear interpolation between recorded samples (nlerp for attitudes); a level
    attitude (1, 0, 0, 0) when the recording has no ``q``; failed agents lie on the
    ground (:meth:`Recording.ground_view`).
    """
    t0, t1 = float(recording.t[0]), float(recording.t[-1])
    fps = replay_fps(t0, t1, fps=fps)
    times = frame_times(t0, t1, fps=fps)
    t = recording.t
    if recording.q is None:
        q = np.zeros((times.shape[0], recording.m, 4))
        q[..., 0] = 1.0
    else:
        q = _interp_quaternions(times, t, recording.q)
    return Frames(
        fps=float(fps),
        t=times,
        y=_interp(times, t, recording.ground_view()),  # a fallen agent lies at z = 0
        q=q,
        r=_interp(times, t, recording.r),
        centres=_interp(times, t, recording.group_centres()),
    )


def budget_note(t0: float, t1: float, *, fps: float) -> str:
    """What a replay of [t0, t1] asked at ``fps`` says when the frame budget lowers its
    rate (the frames, the rate used), else the empty string."""
    used = replay_fps(t0, t1, fps=fps)
    if used == fps:
        return ""
    return (f"{frame_count(t0, t1, fps=used):,} frames at {used:.3g} frames/s (asked {fps:g}): "
            f"a replay holds at most {FRAME_BUDGET:,} frames")


def replay_note(directory: Path | str, *, fps: float = 30.0) -> str:
    """:func:`budget_note` of the run in ``directory`` (its first and last sample read from
    ``results.npz``); the empty string when the file cannot be read by rows."""
    rows = open_rows(directory)
    if rows is None:
        return ""
    t0, t1 = rows.span()
    return budget_note(t0, t1, fps=fps) if t1 > t0 else ""


def _bracketing_rows(rows: RecordingRows, times: NDArray[np.float64]) -> NDArray[np.int64]:
    """The samples each time lies between: for every time x, the last j with t[j] <= x
    and j + 1 (the pair linear interpolation at x uses), with the first and last sample;
    ``t`` read a chunk at a time."""
    j = np.zeros(times.shape[0], dtype=np.int64)
    for start, t in rows.times():
        later = times >= t[0]  # a later chunk that starts at or before x overrides
        j[later] = start + np.searchsorted(t, times[later], side="right") - 1
    return np.unique(np.concatenate([[0, rows.n - 1], j, np.minimum(j + 1, rows.n - 1)]))


def replay_recording(directory: Path | str, *, fps: float = 30.0) -> Recording:
    """What a replay of the run in ``directory`` needs of ``results.npz``.

    A run whose replay fits in :data:`FRAME_BUDGET` frames at ``fps``: the whole
    recording (:func:`load_recording`).  A longer one: only the samples around each
    frame time at the lowered rate (:func:`replay_fps`), read by rows
    (:class:`~niswarm.orchestrator.results.RecordingRows`), so memory does not grow with
    the run; :func:`resample` of it gives the frames it gives of the whole recording.

    Raises:
        FileNotFoundError, RecordingError: as :func:`load_recording`.
    """
    rows = open_rows(directory)
    if rows is None:
        return load_recording(directory)
    t0, t1 = rows.span()
    if not t1 > t0 or frame_count(t0, t1, fps=fps) <= FRAME_BUDGET:
        return load_recording(directory)
    return rows.take(_bracketing_rows(rows, frame_times(t0, t1, fps=replay_fps(t0, t1, fps=fps))))
