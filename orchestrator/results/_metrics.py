"""Run metrics: settle times and peaks per segment between target events, per-agent figures."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from niswarm.models import peak, settle_time

from ._recording import Recording

__all__ = ["THRESHOLDS", "compute_metrics"]

THRESHOLDS = (0.05, 0.01)  # m


def _segments(t: np.ndarray, events: Sequence[float]) -> list[tuple[int, int]]:
    """Index ranges [a, b) split at the event times: [t0, e1), [e1, e2), ..., [eN, t_end]."""
    edges = [0] + [int(np.searchsorted(t, e - 1e-9)) for e in events] + [t.size]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def compute_metrics(rec: Recording, *, events: Sequence[float] = ()) -> dict:
    """``metrics.json``'s content (``docs/orchestrator.md``).

    Args:
        rec: the run's recording (at least one sample).
        events: target event times inside the run [s]; segments split there.
    """
    agents = rec.agents
    e_norm = np.linalg.norm(rec.e, axis=2)      # (n, m)
    e_max = e_norm.max(axis=1)                  # (n,)
    xi_norm = np.linalg.norm(rec.xi, axis=2)
    segments = []
    bounds = _segments(rec.t, events)
    for j, (a, b) in enumerate(bounds):
        t, err = rec.t[a:b], e_max[a:b]
        value, when = peak(t, err)
        last = j == len(bounds) - 1
        segments.append({
            # [t_start, t_end): t_end is the next event; the last segment is closed at the end
            "t_start": float(t[0]), "t_end": float(t[-1] if last else rec.t[b]),
            "settle_time_s": {f"{th:g}": settle_time(t, err, th) for th in THRESHOLDS},
            "peak_e_norm_m": float(value), "t_peak_s": float(when)})
    per_agent = {
        name: {"final_e_norm_m": float(e_norm[-1, i]),
               "rms_e_norm_m": float(np.sqrt(np.mean(e_norm[:, i] ** 2))),
               "peak_xi_norm_m": float(xi_norm[:, i].max())}
        for i, name in enumerate(agents)}
    return {"thresholds_m": list(THRESHOLDS), "segments": segments, "agents": per_agent,
            "samples": int(rec.t.size)}
