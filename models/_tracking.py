"""Formation tracking error and its figures of merit (settling time, peak).

For agent ``i`` the paper's formation tracking error is
``e_i = y_i - h_i - sum_k eta[i, k] r_k`` with ``eta = -L_f^-1 L_tau``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["peak", "settle_time", "tracking_error", "worst_agent_error"]

FloatArray = NDArray[np.float64]


def tracking_error(y: ArrayLike, h: ArrayLike, r: ArrayLike, eta: ArrayLike) -> FloatArray:
    """``e (n, m, 3)`` [m] from ``y (n, m, 3)``, ``h (n, m, 3)``, ``r (n, tau, 3)``,
    ``eta (m, tau)``."""
    y_a, h_a, r_a, eta_a = (np.asarray(a, dtype=float) for a in (y, h, r, eta))
    if y_a.shape != h_a.shape or y_a.ndim != 3:
        raise ValueError(f"'y' and 'h' must both be (n, m, 3) (got {y_a.shape}, {h_a.shape})")
    n, m, _ = y_a.shape
    if eta_a.ndim != 2 or eta_a.shape[0] != m or r_a.shape != (n, eta_a.shape[1], 3):
        raise ValueError(f"'eta' must be ({m}, tau) and 'r' (n, tau, 3) "
                         f"(got {eta_a.shape}, {r_a.shape})")
    return y_a - h_a - np.einsum("ik,nkd->nid", eta_a, r_a)


def worst_agent_error(e: ArrayLike) -> FloatArray:
    """``max_i ||e_i||`` per sample: ``(n,)`` [m] from ``e (n, m, 3)``."""
    return np.max(np.linalg.norm(np.asarray(e, dtype=float), axis=-1), axis=-1)


def settle_time(t: ArrayLike, err: ArrayLike, threshold: float) -> float | None:
    """Time [s] from which ``err`` stays below ``threshold`` until ``t[-1]``.

    ``t (n,)`` increasing, ``err (n,)``.  The crossing is located by linear
    interpolation between the last sample at or above ``threshold`` and the next one.
    Returns ``t[0]`` if ``err`` is below throughout and ``None`` if ``err[-1]`` is not
    below ``threshold`` (never settles within the window).
    """
    t_a, e_a = np.asarray(t, dtype=float), np.asarray(err, dtype=float)
    if t_a.shape != e_a.shape or t_a.ndim != 1 or t_a.size == 0:
        raise ValueError(f"'t' and 'err' must be equal-length 1-D arrays "
                         f"(got {t_a.shape}, {e_a.shape})")
    above = np.flatnonzero(e_a >= threshold)
    if above.size == 0:
        return float(t_a[0])
    j = int(above[-1])
    if j == t_a.size - 1:
        return None
    e0, e1 = e_a[j], e_a[j + 1]
    frac = (e0 - threshold) / (e0 - e1)
    return float(t_a[j] + frac * (t_a[j + 1] - t_a[j]))


def peak(t: ArrayLike, err: ArrayLike) -> tuple[float, float]:
    """``(max err, time of the max)`` over the samples ``t (n,)``, ``err (n,)``."""
    t_a, e_a = np.asarray(t, dtype=float), np.asarray(err, dtype=float)
    if t_a.shape != e_a.shape or t_a.size == 0:
        raise ValueError(f"'t' and 'err' must be equal-length non-empty arrays "
                         f"(got {t_a.shape}, {e_a.shape})")
    k = int(np.argmax(e_a))
    return float(e_a[k]), float(t_a[k])
