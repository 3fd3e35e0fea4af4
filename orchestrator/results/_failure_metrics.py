"""Results of a run with agent failures: the formation centres after a removal changed η,
and each failed agent's way to the ground."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._recording import Recording

__all__ = ["GROUND_TOLERANCE", "failure_metrics", "failure_recording"]

GROUND_TOLERANCE = 0.01  # [m] an agent at z <= this height is on the ground (z = 0)


def _frozen(array: NDArray[np.float64]) -> NDArray[np.float64]:
    array.setflags(write=False)
    return array


def failure_recording(rec: Recording, eta0: NDArray[np.float64],
                      changes: Sequence[tuple[float, NDArray[np.float64]]],
                      failed_at: Mapping[str, float]) -> Recording:
    """``rec`` with the failure times and the formation centres ``c`` and errors ``e`` of
    the η in force.

    Args:
        rec: the recording made with the scenario's η (``eta0``, (m, tau)).
        changes: (time [s], η (m, tau)) from which a removal's η holds, in time order.
        failed_at: agent name -> failure time [s] (``Recording.failed_at``).

    Returns:
        A copy of ``rec`` with ``failed_at``, in which, from each change on, the agents
        whose row of η changed get c = η r and e = y - h - c (the other samples keep
        their bits).
    """
    times = _frozen(np.array([failed_at.get(a, np.nan) for a in rec.agents], dtype=float))
    rec = dataclasses.replace(rec, failed_at=times)
    if not changes:
        return rec
    c, previous = np.array(rec.c), np.asarray(eta0, dtype=float)
    for t, eta in changes:
        rows = np.flatnonzero((eta != previous).any(axis=1))
        after = rec.t >= t - 1e-9 * max(1.0, abs(t))
        c[np.ix_(after, rows)] = np.einsum("ik,nkd->nid", eta[rows], rec.r[after])
        previous = eta
    return dataclasses.replace(rec, c=_frozen(c), e=_frozen(rec.y - rec.h - c))


def _ground(rec: Recording, i: int, t_fail: float) -> dict[str, float | None]:
    """When agent ``i`` first reaches z <= GROUND_TOLERANCE after ``t_fail`` and its
    speed then (backward difference of the recorded positions)."""
    after = np.flatnonzero((rec.t >= t_fail - 1e-9 * max(1.0, abs(t_fail)))
                           & (rec.y[:, i, 2] <= GROUND_TOLERANCE))
    if not after.size:
        return {"t_ground_s": None, "ground_speed_m_s": None}
    j = int(after[0])
    if j == 0:
        return {"t_ground_s": float(rec.t[0]), "ground_speed_m_s": None}
    speed = np.linalg.norm(rec.y[j, i] - rec.y[j - 1, i]) / (rec.t[j] - rec.t[j - 1])
    return {"t_ground_s": float(rec.t[j]), "ground_speed_m_s": float(speed)}


def failure_metrics(rec: Recording, events: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """``metrics.json``'s ``failures``: each failure's entry (agent, mode, times, the
    certificate of the remaining graph) with ``t_ground_s`` and ``ground_speed_m_s``
    (None when it never gets within ``GROUND_TOLERANCE`` of z = 0 in the recording)."""
    return [dict(event) | _ground(rec, rec.agents.index(event["agent"]), event["t_failure_s"])
            for event in events]
