"""``metrics.json`` of a recording too long to hold: :func:`compute_metrics` in chunks.

The same figures as :func:`~niswarm.orchestrator.results.compute_metrics`, bit for bit,
from a :class:`SpooledRecording` read ``rows`` at a time: per-row quantities (‖e_i‖, the
worst error, ‖ξ_i‖, saturation) are computed chunk by chunk; peaks, settle times, counts
and the moving average (a running sum, as ``np.cumsum``) are carried from chunk to chunk;
what needs a whole window (RMS, 95th percentile) is written to a :class:`Series` file and
reduced there as numpy reduces it in memory.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from niswarm.models import peak, settle_time

from . import _series
from ._metrics import MOVING_AVERAGE_S, THRESHOLDS, CommandLimits, check_arguments, row_figures
from ._series import Series
from ._spool import SpooledRecording

__all__ = ["compute_metrics_chunked"]

_ROWS = 1 << 15  # rows read at once


def _nan_max(a: float | None, b: float) -> float:
    """max(a, b) propagating NaN (as ``ndarray.max``); a None: b."""
    if a is None:
        return b
    return math.nan if math.isnan(a) or math.isnan(b) else max(a, b)


class _Peak:
    """``peak(t, x)`` over pieces: the first maximum (a NaN counts as the maximum, as argmax)."""

    def __init__(self) -> None:
        self.value: float | None = None
        self.time = math.nan

    def add(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        value, when = peak(t, x)
        if self.value is None or (not math.isnan(self.value) and (math.isnan(value) or value > self.value)):
            self.value, self.time = value, when


class _Settle:
    """``settle_time(t, x, threshold)`` over pieces: the last sample at or above the
    threshold and the one after it."""

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self.first: float | None = None
        self.last: tuple[float, float] | None = None
        self.after: tuple[float, float] | None = None

    def add(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> None:
        if self.first is None:
            self.first = float(t[0])
        if self.last is not None and self.after is None:
            self.after = (t[0], x[0])
        above = np.flatnonzero(x >= self.threshold)
        if above.size:
            j = int(above[-1])
            self.last = (t[j], x[j])
            self.after = (t[j + 1], x[j + 1]) if j + 1 < t.size else None

    def result(self) -> float | None:
        if self.last is None:
            return self.first
        if self.after is None:
            return None
        return settle_time(np.array([self.last[0], self.after[0]]),
                           np.array([self.last[1], self.after[1]]), self.threshold)


class _MovingAverage:
    """``_moving_average(t, x, window)`` over consecutive pieces: the running sum carried,
    and the samples of the last ``window`` kept for the window's start."""

    def __init__(self, window: float) -> None:
        self.window = window
        self.g = 0  # samples seen
        self.carry = np.float64(0.0)  # c[g] = the sum of the first g samples
        self.tail_t = np.zeros(0)  # t and c of the samples g - len(tail) .. g - 1
        self.tail_c = np.zeros(0)

    def add(self, t: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
        cc = np.cumsum(np.concatenate([[self.carry], x]))  # c[g] .. c[g + len]
        all_t = np.concatenate([self.tail_t, t])
        all_c = np.concatenate([self.tail_c, cc])
        h0 = self.g - self.tail_t.size  # the global index of all_t[0]
        first = np.searchsorted(all_t, t - self.window, side="right")
        idx = np.arange(self.g, self.g + t.size)
        out = (all_c[idx + 1 - h0] - all_c[first]) / (idx + 1 - (first + h0))
        keep = int(np.searchsorted(all_t, all_t[-1] - self.window, side="right"))
        self.tail_t, self.tail_c = all_t[keep:], all_c[keep:all_t.size]
        self.carry, self.g = all_c[-1], self.g + t.size
        return out


def _segments(spooled: SpooledRecording, events: Sequence[float]) -> list[tuple[int, int]]:
    """``_metrics._segments`` from the spool: [a, b) split at the event times."""
    edges = [0] * len(events)
    for _, chunk in spooled.chunks(1 << 20, ("t",)):
        for j, e in enumerate(events):
            edges[j] += int(np.searchsorted(chunk.t, e - 1e-9))
    edges = [0, *edges, spooled.n]
    return [(a, b) for a, b in zip(edges, edges[1:]) if b > a]


def _time(spooled: SpooledRecording, k: int) -> float:
    return float(spooled.spool.read("t", k, k + 1)[0])


class _GroupWindow:
    """A group's steady window: its agents' values as ``compute_metrics`` reduces them —
    ``e_norm[half:b, members]`` (numpy lays a fancy-indexed slice out agent by agent:
    that memory order is the order of its sum), or with a failed agent in the window the
    kept values in row order (``norms[keep]``)."""

    def __init__(self, folder: Path, name: str, members: int, limit: int, failures: bool) -> None:
        self.folder, self.name, self.limit = folder, name, limit
        self.columns = [Series(folder / f"{name}-col{i}.f8", limit=limit) for i in range(members)]
        self.kept = Series(folder / f"{name}-kept.f8", limit=limit) if failures else None
        self.all_kept = True

    def add(self, norms: NDArray[np.float64], keep: NDArray[np.bool_] | None) -> None:
        for i, column in enumerate(self.columns):
            column.append(norms[:, i])
        if keep is not None:
            self.kept.append(norms[keep])
            self.all_kept &= bool(keep.all())

    def figures(self) -> tuple[float, float]:
        if self.kept is not None and not self.all_kept:
            return self.kept.rms(), self.kept.p95()
        whole = Series(self.folder / f"{self.name}.f8", limit=self.limit)
        for column in self.columns:
            for chunk in column.chunks():
                whole.append(chunk)
        return whole.rms(), whole.p95()


class _Agent:
    """One agent's running figures."""

    def __init__(self, folder: Path, i: int, bounds: list[tuple[int, int]], limit: int) -> None:
        self.all = Series(folder / f"agent{i}.f8", limit=limit)
        self.steady = [Series(folder / f"agent{i}-steady{j}.f8", limit=limit) for j in range(len(bounds))]
        self.final = math.nan
        self.xi_max: float | None = None
        self.saturated = 0

    def figures(self, with_saturation: bool, dt: float) -> dict:
        out = {"final_e_norm_m": float(self.final), "rms_e_norm_m": self.all.rms(),
               "peak_xi_norm_m": float(self.xi_max) if self.xi_max is not None else math.nan,
               "steady": [{"rms_e_norm_m": s.rms(), "p95_e_norm_m": s.p95()} for s in self.steady]}
        if with_saturation:
            out["saturation_time_s"] = float(self.saturated * dt)
        return out


def compute_metrics_chunked(spooled: SpooledRecording, *, scratch: Path, events: Sequence[float] = (),
                            limits: Sequence[CommandLimits | None] | None = None,
                            failed_at: Mapping[str, float] | None = None,
                            rows: int | None = None, limit: int | None = None) -> dict:
    """:func:`compute_metrics` of ``spooled`` (the same dict, bit for bit), reading ``rows``
    rows at a time (default 32768) and holding at most ``limit`` values of a window
    (default 2**21); ``scratch``: a folder
    for the windows' values (created; removed by the caller)."""
    agents, m = spooled.agents, len(spooled.agents)
    rows, limit = rows or _ROWS, limit or _series._LIMIT
    failed_at = dict(failed_at or {})
    until = check_arguments(agents, limits, failed_at)
    scratch.mkdir(parents=True, exist_ok=True)
    bounds = _segments(spooled, events)
    halves = [a + (b - a) // 2 for a, b in bounds]
    groups = [np.flatnonzero(spooled.groups == g) for g in range(len(spooled.group_names))]
    seg_peak = [_Peak() for _ in bounds]
    seg_settle = [[_Settle(th) for th in THRESHOLDS] for _ in bounds]
    per_agent = [_Agent(scratch, i, bounds, limit) for i in range(m)]
    g_steady = [[_GroupWindow(scratch, f"group{g}-steady{j}", len(members), limit, bool(failed_at))
                 for j in range(len(bounds))] for g, members in enumerate(groups)]
    g_ma = [_MovingAverage(MOVING_AVERAGE_S) for _ in groups]
    g_settle = [[[_Settle(th) for th in THRESHOLDS] for _ in bounds] for _ in groups]
    g_saturated = [0] * len(groups)
    last_active = np.ones(m, dtype=bool)
    for start, chunk in spooled.chunks(rows, ("t", "e", "xi", "u")):
        t, stop = chunk.t, start + chunk.t.size
        rows_k = row_figures(t, chunk.e, chunk.xi, chunk.u, limits, until)
        active, e_norm, e_max, xi_norm, saturated = (rows_k.active, rows_k.e_norm, rows_k.e_max, rows_k.xi_norm,
                                                     rows_k.saturated)
        if active is not None:
            last_active = active[-1]
        pieces = [(j, slice(max(a, start) - start, min(b, stop) - start))
                  for j, (a, b) in enumerate(bounds) if a < stop and b > start]
        steady = [(j, slice(max(halves[j], start) - start, min(bounds[j][1], stop) - start))
                  for j in range(len(bounds)) if halves[j] < stop and bounds[j][1] > start]
        for j, rows_j in pieces:
            seg_peak[j].add(t[rows_j], e_max[rows_j])
            for s in seg_settle[j]:
                s.add(t[rows_j], e_max[rows_j])
        for i, agent in enumerate(per_agent):
            keep = None if active is None else active[:, i]  # all True until it fails
            col = e_norm[:, i] if keep is None else e_norm[keep, i]
            agent.all.append(col)
            if col.size:
                agent.final = col[-1]
                agent.xi_max = _nan_max(agent.xi_max, float((xi_norm[:, i] if keep is None
                                                             else xi_norm[keep, i]).max()))
            for j, rows_j in steady:
                vals = e_norm[rows_j, i]
                agent.steady[j].append(vals if keep is None else vals[keep[rows_j]])
            if saturated is not None:
                agent.saturated += int(saturated[:, i].sum())
        for g, members in enumerate(groups):
            ma = g_ma[g].add(t, e_norm[:, members].max(axis=1))
            for j, rows_j in pieces:
                for s in g_settle[g][j]:
                    s.add(t[rows_j], ma[rows_j])
            for j, rows_j in steady:
                g_steady[g][j].add(e_norm[rows_j][:, members],
                                   None if active is None else active[rows_j][:, members])
            if saturated is not None:
                g_saturated[g] += int(saturated[:, members].any(axis=1).sum())
    return _assemble(spooled, bounds, halves, seg_peak, seg_settle, per_agent, groups, g_steady, g_settle,
                     g_saturated, last_active, limits is not None, failed_at)


def _assemble(spooled: SpooledRecording, bounds: list[tuple[int, int]], halves: list[int],
              seg_peak: list[_Peak], seg_settle: list[list[_Settle]], per_agent: list[_Agent],
              groups: list[NDArray[np.int64]], g_steady: list[list[_GroupWindow]],
              g_settle: list[list[list[_Settle]]], g_saturated: list[int], last_active: NDArray[np.bool_],
              with_saturation: bool, failed_at: Mapping[str, float]) -> dict:
    """The dict :func:`compute_metrics` returns, in its key order."""
    n, agents = spooled.n, spooled.agents
    segments = []
    for j, (a, b) in enumerate(bounds):
        last = j == len(bounds) - 1
        segments.append({
            "t_start": _time(spooled, a), "t_end": _time(spooled, n - 1 if last else b),
            "settle_time_s": {f"{th:g}": s.result() for th, s in zip(THRESHOLDS, seg_settle[j])},
            "peak_e_norm_m": float(seg_peak[j].value), "t_peak_s": float(seg_peak[j].time)})
    dt = _time(spooled, 1) - _time(spooled, 0) if n > 1 else 0.0
    figures = {}
    for i, name in enumerate(agents):
        figures[name] = per_agent[i].figures(with_saturation, dt)
        if not last_active[i]:  # failed within the recording (compute_metrics' _failed_agent)
            figures[name]["failed_at_s"] = float(failed_at[name])
    out_groups: dict[str, dict] = {}
    for g, name in enumerate(spooled.group_names):
        members = groups[g]
        segments_g = []
        for j in range(len(bounds)):
            rms, p95 = g_steady[g][j].figures()
            segments_g.append({
                "steady_from_s": _time(spooled, halves[j]), "rms_e_norm_m": rms, "p95_e_norm_m": p95,
                "ma_settle_time_s": {f"{th:g}": s.result() for th, s in zip(THRESHOLDS, g_settle[g][j])}})
        entry: dict = {"agents": [agents[i] for i in members], "segments": segments_g}
        if with_saturation:
            entry["saturation_time_s"] = float(g_saturated[g] * dt)
        if failed_at:
            entry["agents_remaining"] = [agents[i] for i in members if last_active[i]]
        out_groups[name] = entry
    for series in (s for a in per_agent for s in (a.all, *a.steady)):
        series.close()
    return {"thresholds_m": list(THRESHOLDS), "segments": segments, "agents": figures,
            "groups": out_groups, "moving_average_s": MOVING_AVERAGE_S, "samples": int(n)}
