"""Playback: a :class:`~niswarm.orchestrator.results.Recording` resampled on a uniform clock."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from niswarm.orchestrator.results import Recording, RecordingError, load_recording

__all__ = ["RecordingError", "Recording", "Frames", "load_recording", "resample", "frame_times"]

MAX_FPS = 50.0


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


def frame_times(t0: float, t1: float, *, fps: float) -> NDArray[np.float64]:
    """Uniform playback times t0 + k/fps for k = 0..K, plus t1 if not on the grid [s]."""
    if not (math.isfinite(fps) and 0.0 < fps <= MAX_FPS):
        raise ValueError(f"'fps' must be in (0, {MAX_FPS:g}] (got {fps!r})")
    if not t1 > t0:
        raise ValueError(f"'t1' must be > 't0' (got t0={t0!r}, t1={t1!r})")
    k_last = math.floor((t1 - t0) * fps + 1e-9)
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
    """Resample positions, attitudes, targets and group centres to ``fps`` ≤ 50 frames/s.

    Linear interpolation between recorded samples (nlerp for attitudes); a level
    attitude (1, 0, 0, 0) when the recording has no ``q``; failed agents lie on the
    ground (:meth:`Recording.ground_view`).
    """
    times = frame_times(float(recording.t[0]), float(recording.t[-1]), fps=fps)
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
