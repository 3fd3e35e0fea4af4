"""The growth per step of a swarm's horizontal error envelope, shared by the Crazyflie
certificate checks (``crazyflie_certificate.py``, ``crazyflie_answer.py``)."""

from __future__ import annotations

import numpy as np

__all__ = ["envelope_growth"]


def envelope_growth(t: np.ndarray, e: np.ndarray, lo: float, hi: float, step: float, *,
                    finite_only: bool = False) -> float:
    """Least-squares slope of log(max over 1 s windows of ‖e_xy‖) per communication step.

    Args:
        t, e: (n,) times [s] and (n, m, 3) errors [m] of a run.
        lo, hi: the window [lo, hi) [s] fitted.
        step: the communication step [s].
        finite_only: leave out the points whose ‖e_xy‖ is not finite.
    """
    norm = np.sqrt((e[:, :, :2] ** 2).sum(axis=(1, 2)))
    k = (t >= lo) & (t < hi)
    if finite_only:
        k &= np.isfinite(norm)
    w = round(1.0 / step)
    tt, ee = t[k], norm[k]
    n = len(tt) // w
    tm = np.array([tt[i * w:(i + 1) * w].mean() for i in range(n)])
    em = np.array([ee[i * w:(i + 1) * w].max() for i in range(n)])
    return float(np.polyfit(tm, np.log(em), 1)[0] * step)
