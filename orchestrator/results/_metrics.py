"""Run metrics: settle times and peaks per segment between target events, per-agent figures,
and the figures of noisy runs per group and per agent (steady RMS and 95th percentile of
‖e_i‖, settle time of a moving-average error, command saturation time)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from niswarm.models import peak, settle_time

from ._recording import Recording

__all__ = ["MOVING_AVERAGE_S", "THRESHOLDS", "CommandLimits", "RowFigures", "check_arguments", "compute_metrics",
           "row_figures"]

THRESHOLDS = (0.05, 0.01)  # m
MOVING_AVERAGE_S = 1.0  # s, window of the moving-average error


@dataclass(frozen=True, slots=True)
class CommandLimits:
    """What a quadcopter's inner loop can do (it clips the command beyond these).

    Attributes:
        a_z_min, a_z_max: collective specific thrust range, collective_thrust_min/max
            divided by the mass [m/s²]; gravity [m/s²]; tilt_max [rad].
    """

    a_z_min: float
    a_z_max: float
    gravity: float
    tilt_max: float

    def saturated(self, u: NDArray[np.float64]) -> NDArray[np.bool_]:
        """(n,) whether the commands u (n, 3) [m/s²] are clipped: the vertical specific
        thrust is out of range, or the horizontal part exceeds what the tilt and the
        thrust allow (the inner loop's ``limit_specific_thrust``)."""
        lo, hi = np.float64(self.a_z_min), np.float64(self.a_z_max)  # numpy: inf, not raise
        a_z = u[:, 2] + self.gravity
        clipped_z = (a_z < lo) | (a_z > hi)
        a_z = np.clip(a_z, lo, hi)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged run's inf/NaN: clipped
            h_max = np.minimum(a_z * np.tan(self.tilt_max),
                               np.sqrt(np.maximum((hi - a_z) * (hi + a_z), 0.0)))
        return clipped_z | (np.hypot(u[:, 0], u[:, 1]) > h_max)


def _moving_average(t: NDArray[np.float64], x: NDArray[np.float64],
                    window: float) -> NDArray[np.float64]:
    """Causal mean of x (n,) over the samples in (t - window, t]."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    first = np.searchsorted(t, t - window, side="right")
    idx = np.arange(t.size)
    return (c[idx + 1] - c[first]) / (idx + 1 - first)


def _steady(norms: NDArray[np.float64], keep: NDArray[np.bool_] | None = None) -> dict[str, float]:
    """RMS and 95th percentile of ‖e‖ samples (any shape) [m]; ``keep`` (same shape):
    only those samples (NaN when none is kept)."""
    if keep is not None and not keep.all():
        norms = norms[keep]
        if not norms.size:
            return {"rms_e_norm_m": float("nan"), "p95_e_norm_m": float("nan")}
    with np.errstate(invalid="ignore"):  # overflowed norms: inf - inf inside the percentile
        p95 = float(np.percentile(norms, 95.0))
    return {"rms_e_norm_m": float(np.sqrt(np.mean(norms**2))), "p95_e_norm_m": p95}


def _group_metrics(rec: Recording, e_norm: NDArray[np.float64],
                   bounds: list[tuple[int, int]], saturated: NDArray[np.bool_] | None,
                   dt: float, active: NDArray[np.bool_] | None = None) -> dict[str, dict]:
    """Per group, per segment: the steady window (the segment's second half), RMS and 95th
    percentile of ‖e_i‖ over it (all the group's agents), the settle time of the moving
    average of max_i ‖e_i‖; the group's command saturation time.  ``e_norm`` is 0 where
    an agent is not ``active`` (failed); RMS and percentiles skip those samples."""
    out: dict[str, dict] = {}
    for g, name in enumerate(rec.group_names):
        members = rec.group_members(g)
        keep = None if active is None else active[:, members]
        worst = e_norm[:, members].max(axis=1)
        ma = _moving_average(rec.t, worst, MOVING_AVERAGE_S)
        segments = []
        for a, b in bounds:
            half = a + (b - a) // 2
            segments.append({
                "steady_from_s": float(rec.t[half]),
                **_steady(e_norm[half:b, members], None if keep is None else keep[half:b]),
                "ma_settle_time_s": {f"{th:g}": settle_time(rec.t[a:b], ma[a:b], th)
                                     for th in THRESHOLDS}})
        entry: dict = {"agents": [rec.agents[i] for i in members], "segments": segments}
        if saturated is not None:
            entry["saturation_time_s"] = float(saturated[:, members].any(axis=1).sum() * dt)
        if keep is not None:
            entry["agents_remaining"] = [rec.agents[i] for i, a in zip(members, keep[-1]) if a]
        out[name] = entry
    return out


def check_arguments(agents: Sequence[str], limits: Sequence[CommandLimits | None] | None,
                    failed_at: Mapping[str, float]) -> NDArray[np.float64] | None:
    """``compute_metrics``' checks of its arguments, then (m,) the time before which each
    agent is active (inf: it does not fail), or None when none fails.

    Raises:
        ValueError: ``limits`` has not one entry per agent, or ``failed_at`` names an unknown agent.
    """
    if limits is not None and len(limits) != len(agents):
        raise ValueError(f"'limits' needs one entry per agent: {len(agents)} (got {len(limits)})")
    if not failed_at:
        return None
    unknown = sorted(set(failed_at) - set(agents))
    if unknown:
        raise ValueError(f"'failed_at' names unknown agent(s) {unknown}")
    until = np.full(len(agents), np.inf)
    for name, t in failed_at.items():
        until[list(agents).index(name)] = t - 1e-9 * max(1.0, abs(t))
    return until


@dataclass(frozen=True, slots=True)
class RowFigures:
    """The per-row quantities of ``rows`` points (the whole recording, or a chunk of it).

    Attributes:
        active: (rows, m) True where an agent has not failed yet (None when none fails).
        e_norm: (rows, m) ‖e_i‖ [m], 0 where the agent is not active (a failed agent never
            sets a worst case).
        e_max: (rows,) the worst of them [m].
        xi_norm: (rows, m) ‖ξ_i‖ [m].
        saturated: (rows, m) whether an active agent's command is clipped (None without limits).
    """

    active: NDArray[np.bool_] | None
    e_norm: NDArray[np.float64]
    e_max: NDArray[np.float64]
    xi_norm: NDArray[np.float64]
    saturated: NDArray[np.bool_] | None


def row_figures(t: NDArray[np.float64], e: NDArray[np.float64], xi: NDArray[np.float64],
                u: NDArray[np.float64], limits: Sequence[CommandLimits | None] | None,
                until: NDArray[np.float64] | None) -> RowFigures:
    """The :class:`RowFigures` of the points at times ``t`` (n,) with errors ``e``, ``xi`` and
    commands ``u`` (n, m, 3); ``until`` from :func:`check_arguments`."""
    active = None if until is None else t[:, None] < until[None, :]
    e_norm = np.linalg.norm(e, axis=2)
    if active is not None:
        e_norm = np.where(active, e_norm, 0.0)
    saturated = None
    if limits is not None:
        saturated = np.zeros(e_norm.shape, dtype=bool)
        for i, lim in enumerate(limits):
            if lim is not None:
                saturated[:, i] = lim.saturated(u[:, i])
        if active is not None:
            saturated &= active  # a failed agent's command is its failure's, not the loop's
    return RowFigures(active, e_norm, e_norm.max(axis=1), np.linalg.norm(xi, axis=2), saturated)


def _failed_agent(e_norm: NDArray[np.float64], xi_norm: NDArray[np.float64],
                  active: NDArray[np.bool_], bounds: list[tuple[int, int]],
                  saturated: NDArray[np.bool_] | None, dt: float) -> dict:
    """The per-agent figures of an agent that failed, over its samples before the failure
    (NaN where it has none)."""
    e, nan = e_norm[active], float("nan")
    out = {"final_e_norm_m": float(e[-1]) if e.size else nan,
           "rms_e_norm_m": float(np.sqrt(np.mean(e**2))) if e.size else nan,
           "peak_xi_norm_m": float(xi_norm[active].max()) if e.size else nan,
           "steady": [_steady(e_norm[a + (b - a) // 2:b], active[a + (b - a) // 2:b])
                      for a, b in bounds]}
    if saturated is not None:
        out["saturation_time_s"] = float((saturated & active).sum() * dt)
    return out


def _segments(t: np.ndarray, events: Sequence[float]) -> list[tuple[int, int]]:
    """Index ranges [a, b) split at the event times: [t0, e1), [e1, e2), ..., [eN, t_end]."""
    edges = [0] + [int(np.searchsorted(t, e - 1e-9)) for e in events] + [t.size]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def compute_metrics(rec: Recording, *, events: Sequence[float] = (),
                    limits: Sequence[CommandLimits | None] | None = None,
                    failed_at: Mapping[str, float] | None = None) -> dict:
    """``metrics.json``'s content (``docs/orchestrator.md``).

    Args:
        rec: the run's recording (at least one sample).
        events: target event times inside the run [s]; segments split there.
        limits: per agent (recording order), the command limits of its plant, or None
            for a plant without (the double integrator); saturation times are reported
            when given.
        failed_at: agent name -> failure time [s]: from then on the agent is excluded
            from every figure (its own figures cover the time before its failure).

    Raises:
        ValueError: when ``limits`` does not have one entry per agent, or ``failed_at``
            names an unknown agent.
    """
    agents = rec.agents
    rows = row_figures(rec.t, rec.e, rec.xi, rec.u, limits, check_arguments(agents, limits, failed_at or {}))
    active, e_norm, e_max, xi_norm, saturated = rows.active, rows.e_norm, rows.e_max, rows.xi_norm, rows.saturated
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
    dt = float(rec.t[1] - rec.t[0]) if rec.n > 1 else 0.0  # the recording period [s]
    per_agent = {}
    for i, name in enumerate(agents):
        if active is not None and not active[:, i].all():
            per_agent[name] = _failed_agent(e_norm[:, i], xi_norm[:, i], active[:, i], bounds,
                                            None if saturated is None else saturated[:, i], dt)
            per_agent[name]["failed_at_s"] = float(failed_at[name])
            continue
        per_agent[name] = {
            "final_e_norm_m": float(e_norm[-1, i]),
            "rms_e_norm_m": float(np.sqrt(np.mean(e_norm[:, i] ** 2))),
            "peak_xi_norm_m": float(xi_norm[:, i].max()),
            "steady": [_steady(e_norm[a + (b - a) // 2:b, i]) for a, b in bounds]}
        if saturated is not None:
            per_agent[name]["saturation_time_s"] = float(saturated[:, i].sum() * dt)
    return {"thresholds_m": list(THRESHOLDS), "segments": segments, "agents": per_agent,
            "groups": _group_metrics(rec, e_norm, bounds, saturated, dt, active),
            "moving_average_s": MOVING_AVERAGE_S, "samples": int(rec.t.size)}
