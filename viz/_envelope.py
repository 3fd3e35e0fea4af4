"""The samples a long run's figures are drawn from: each bin's extremes of every drawn series.

A figure of a run with more than :data:`PLOT_ROWS` samples would draw millions of points
per line (a slow figure, a large SVG) from arrays read whole.  :func:`plot_recording`
instead reads ``results.npz`` a chunk at a time and keeps, for every series the figures
draw (‖e_i‖, ‖ξ_i‖, each agent's and target's x and y), the sample of its minimum and
of its maximum in each of a fixed number of bins (a min/max envelope: every peak and the
exact global extremes stay visible), plus the first and last sample and each failed
agent's last sample before its failure; the figures are then drawn from those rows.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from niswarm.orchestrator.results import Recording, RecordingRows, load_recording, open_rows

__all__ = ["PLOT_ROWS", "envelope_rows", "plot_recording", "plot_rows", "segment_mask", "segment_rows",
           "report_recording"]

# Samples a figure is drawn from at most: below it every sample (the figures of a run of
# up to 500 s at h = 0.01 s are unchanged); above it each series' per-bin min and max
# (4 agents: ~1,300 bins), which keeps an SVG of the three time-series figures near 1 MB.
PLOT_ROWS = 50_000


def envelope_rows(high: NDArray[np.float64], *, per_bin: int,
                  low: NDArray[np.float64] | None = None) -> NDArray[np.int64]:
    """Row indices (ascending, each once) of every column's maximum of ``high`` and
    minimum of ``low`` (default: ``high``) in each bin of ``per_bin`` consecutive rows
    (the last bin may be shorter); ``high``/``low``: (k,) or (k, s)."""
    if per_bin < 1:
        raise ValueError(f"'per_bin' must be >= 1 (got {per_bin})")
    hi = high.reshape(high.shape[0], -1)
    lo = hi if low is None else low.reshape(low.shape[0], -1)
    k, full = hi.shape[0], hi.shape[0] // per_bin
    out = []
    if full:
        starts = (np.arange(full) * per_bin)[:, None]
        out += [starts + np.argmax(hi[:full * per_bin].reshape(full, per_bin, -1), axis=1),
                starts + np.argmin(lo[:full * per_bin].reshape(full, per_bin, -1), axis=1)]
    if k > full * per_bin:
        out += [full * per_bin + np.argmax(hi[full * per_bin:], axis=0),
                full * per_bin + np.argmin(lo[full * per_bin:], axis=0)]
    return np.unique(np.concatenate([a.ravel() for a in out])).astype(np.int64)


def _series(chunk: dict[str, NDArray[np.float64]], after: NDArray[np.bool_]) -> tuple[NDArray, NDArray]:
    """(high, low) columns of one chunk: ‖e_i‖ and ‖ξ_i‖ (an agent's samples from its
    failure on left out: its lines end there), then x and y of every agent and target."""
    norms = np.concatenate([np.linalg.norm(chunk["e"], axis=-1), np.linalg.norm(chunk["xi"], axis=-1)], axis=1)
    gone = np.concatenate([after, after], axis=1)
    xy = np.concatenate([chunk["y"][..., 0], chunk["y"][..., 1], chunk["r"][..., 0], chunk["r"][..., 1]], axis=1)
    high = np.concatenate([np.where(gone, -np.inf, norms), xy], axis=1)
    low = np.concatenate([np.where(gone, np.inf, norms), xy], axis=1)
    return high, low


def plot_rows(rows: RecordingRows, *, budget: int = PLOT_ROWS) -> NDArray[np.int64]:
    """The rows :func:`plot_recording` keeps of a recording with more than ``budget``
    samples: at most ``budget`` (unless one bin's extremes alone exceed it: > budget / 8
    agents)."""
    m, tau = rows.m, len(rows.targets)
    per_row = 2 * (4 * m + 2 * tau)  # a min and a max of every series
    bins = max(1, (budget - 2 - m) // per_row)
    per_bin = math.ceil(rows.n / bins)
    size = per_bin * max(1, rows.chunk_rows() // per_bin)  # chunks hold whole bins
    failed = rows.failed_at if rows.failed_at is not None else np.full(m, np.nan)
    keep = [np.array([0, rows.n - 1], dtype=np.int64)]
    before = np.zeros(m, dtype=np.int64)  # samples before each agent's failure
    for (start, t), (_, chunk) in zip(rows.times(rows=size), rows.chunks(("e", "xi", "y", "r"), rows=size)):
        after = t[:, None] >= failed[None, :]  # NaN: never
        high, low = _series(chunk, after)
        keep.append(start + envelope_rows(high, per_bin=per_bin, low=low))
        before += np.count_nonzero(~after, axis=0)
    ends = before[np.isfinite(failed) & (before > 0)] - 1  # each failed agent's last sample (its x marker)
    return np.unique(np.concatenate([*keep, ends]))


def plot_recording(directory: Path | str, *, budget: int = PLOT_ROWS) -> Recording:
    """What the figures of the run in ``directory`` are drawn from: the whole recording
    (:func:`load_recording`) up to ``budget`` samples, else the rows of :func:`plot_rows`
    read by rows (memory bounded whatever the run's length).

    Raises:
        FileNotFoundError, RecordingError: as :func:`load_recording`.
    """
    rows = open_rows(directory)
    if rows is None or rows.n <= budget:
        return load_recording(directory)
    return rows.take(plot_rows(rows, budget=budget))


def segment_mask(t: NDArray[np.float64], segment: Mapping[str, Any], *, last: bool) -> NDArray[np.bool_]:
    """The samples of ``t`` in a ``metrics.json`` segment (``t_start``, ``t_end``; the last
    segment includes its end)."""
    upper = (t <= segment["t_end"] + 1e-9) if last else (t < segment["t_end"] - 1e-9)
    return (t >= segment["t_start"] - 1e-9) & upper


class _SegmentRows:
    """The rows the report's per-group-and-segment table reads, gathered chunk by chunk:
    each (group, segment)'s first and last sample, its first maximum of the group's worst
    ‖e_i‖, and for every threshold the last sample at or above it and the next one."""

    def __init__(self, groups: int, segments: int, thresholds: int) -> None:
        self.first = np.full((groups, segments), -1, dtype=np.int64)
        self.last = np.full((groups, segments), -1, dtype=np.int64)
        self.best = np.full((groups, segments), -np.inf)
        self.best_row = np.full((groups, segments), -1, dtype=np.int64)
        self.above = np.full((groups, segments, thresholds), -1, dtype=np.int64)

    def update(self, g: int, j: int, rows: NDArray[np.int64], worst: NDArray[np.float64],
               thresholds: Sequence[float]) -> None:
        """Fold in the samples ``rows`` (file rows, ascending) of segment j with their
        ``worst`` error."""
        if self.first[g, j] < 0:
            self.first[g, j] = rows[0]
        self.last[g, j] = rows[-1]
        k = int(np.argmax(worst))
        if worst[k] > self.best[g, j]:  # strictly: the first maximum stays
            self.best[g, j], self.best_row[g, j] = worst[k], rows[k]
        for h, th in enumerate(thresholds):
            hits = np.flatnonzero(worst >= th)
            if hits.size:
                self.above[g, j, h] = rows[hits[-1]]

    def rows(self, n: int) -> NDArray[np.int64]:
        """The rows found (each once, ascending; ``n``: samples in the file)."""
        above = self.above[self.above >= 0]
        found = np.concatenate([self.first.ravel(), self.last.ravel(), self.best_row.ravel(), above,
                                np.minimum(above + 1, n - 1)])
        return np.unique(found[found >= 0])


def segment_rows(rows: RecordingRows, segments: Sequence[Mapping[str, Any]],
                 thresholds: Sequence[float]) -> NDArray[np.int64]:
    """The samples from which the report's per-group-and-segment peaks and settle times
    come out as from the whole recording (:class:`_SegmentRows`), read a chunk at a time."""
    found = _SegmentRows(len(rows.group_names), len(segments), len(thresholds))
    members = [np.flatnonzero(rows.groups == g) for g in range(len(rows.group_names))]
    for (start, t), (_, chunk) in zip(rows.times(), rows.chunks(("e",))):
        norms = np.linalg.norm(chunk["e"], axis=2)
        for j, segment in enumerate(segments):
            inside = np.flatnonzero(segment_mask(t, segment, last=j == len(segments) - 1))
            if inside.size == 0:
                continue
            for g, who in enumerate(members):
                found.update(g, j, start + inside, norms[inside][:, who].max(axis=1), thresholds)
    return found.rows(rows.n)


def report_recording(directory: Path | str, metrics: Mapping[str, Any] | None, *,
                     budget: int = PLOT_ROWS) -> Recording:
    """What the report's tables and cursor read of the run in ``directory``: the whole
    recording up to ``budget`` samples, else the figures' rows (:func:`plot_rows`) and
    those of the per-group-and-segment table (:func:`segment_rows`, from ``metrics``:
    ``metrics.json``), so the table's figures are those of the whole recording."""
    rows = open_rows(directory)
    if rows is None or rows.n <= budget:
        return load_recording(directory)
    keep = [plot_rows(rows, budget=budget)]
    if metrics is not None:
        keep.append(segment_rows(rows, metrics.get("segments", []),
                                 [float(v) for v in metrics.get("thresholds_m", [])]))
    return rows.take(np.concatenate(keep))
