"""Sweep figures (matplotlib object API, no pyplot): a metric against one axis with
percentile bands, a heat map over two axes, and the stability map with measured outcomes.

``write_sweep_plots(DIR)`` reads ``DIR/sweep.json`` and ``DIR/sweep.parquet`` and writes
PNGs into ``DIR/plots/``.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..results import write_bytes_atomic
from ..scenario import loads_scenario
from ._stability_map import StabilityMap, stability_map

__all__ = ["SIGMA_PATH", "STEP_PATH", "read_table", "write_sweep_plots"]

SIGMA_PATH = "controller.sigma"
STEP_PATH = "simulation.communication_step"
_BANDS = ((10, 90), (25, 75))
_STATUS_MARKS = {"completed": ("o", "#2b8a3e"), "diverged": ("x", "#c92a2a"),
                 "failed": ("s", "#e67700")}


def read_table(out_dir: Path) -> dict[str, list[Any]]:
    """``sweep.parquet`` as ``{column: values}`` (rows in case order)."""
    import pyarrow.parquet as pq

    return pq.read_table(Path(out_dir) / "sweep.parquet").to_pydict()


def _numeric(values: Sequence[Any]) -> bool:
    return bool(values) and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                for v in values)


def _floats(values: Sequence[Any]) -> np.ndarray:
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


def _completed_metric(table: Mapping[str, list[Any]], metric: str) -> np.ndarray:
    """The metric of completed cases; NaN for every other status (diverged, failed ...)."""
    y = _floats(table[metric])
    status = table.get("status", ["completed"] * y.size)
    return np.where([s == "completed" for s in status], y, np.nan)


def _save(fig: Any, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=130)
    write_bytes_atomic(path, buf.getvalue())
    return path


def _log_axis(values: np.ndarray) -> bool:
    v = values[np.isfinite(values)]
    return v.size > 2 and bool(np.all(v > 0)) and v.max() / v.min() > 20


def figure_metric_vs_axis(table: Mapping[str, list[Any]], axis: str, metric: str) -> Any:
    """The metric's median against ``axis``, with 10–90 % and 25–75 % bands over every
    other completed case at the same axis value (seeds, repeats, other axes)."""
    from matplotlib.figure import Figure

    x, y = _floats(table[axis]), _completed_metric(table, metric)
    xs = np.unique(x[np.isfinite(x)])
    groups = [y[(x == v) & np.isfinite(y)] for v in xs]
    keep = [k for k, g in enumerate(groups) if g.size]
    xs = xs[keep]
    groups = [groups[k] for k in keep]
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    for (lo, hi), alpha in zip(_BANDS, (0.18, 0.32)):
        if xs.size:
            ax.fill_between(xs, [np.percentile(g, lo) for g in groups],
                            [np.percentile(g, hi) for g in groups], alpha=alpha,
                            color="#1c7ed6", lw=0, label=f"{lo}–{hi} %")
    ax.plot(xs, [np.median(g) for g in groups], "o-", color="#1c7ed6", label="median")
    ax.set_xlabel(axis)
    ax.set_ylabel(metric)
    if _log_axis(x):
        ax.set_xscale("log")
    n = max((g.size for g in groups), default=0)
    ax.set_title(f"{metric} vs {axis} (completed cases, up to {n} per point)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figure_heatmap(table: Mapping[str, list[Any]], x_axis: str, y_axis: str, metric: str) -> Any:
    """The metric's median over the completed cases per (``x_axis``, ``y_axis``) cell;
    cells without one stay blank."""
    from matplotlib.figure import Figure

    x, y, z = _floats(table[x_axis]), _floats(table[y_axis]), _completed_metric(table, metric)
    xs, ys = np.unique(x[np.isfinite(x)]), np.unique(y[np.isfinite(y)])
    grid = np.full((ys.size, xs.size), np.nan)
    for i, yv in enumerate(ys):
        for j, xv in enumerate(xs):
            cell = z[(x == xv) & (y == yv) & np.isfinite(z)]
            if cell.size:
                grid[i, j] = np.median(cell)
    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    mesh = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
    ax.set_xticks(range(xs.size), [f"{v:g}" for v in xs], rotation=45, fontsize=7)
    ax.set_yticks(range(ys.size), [f"{v:g}" for v in ys], fontsize=7)
    ax.set_xlabel(x_axis)
    ax.set_ylabel(y_axis)
    ax.set_title(f"median {metric} (completed cases; blank: none)")
    fig.colorbar(mesh, ax=ax, label=metric)
    fig.tight_layout()
    return fig


def figure_stability_map(smap: StabilityMap, *, measured: Sequence[tuple[float, float, str]] = (),
                         title: str = "") -> Any:
    """log10 of the spectral radius over (h, sigma), the rho = 1 boundary, and measured
    case outcomes ``(sigma, h, status)`` overlaid."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    with np.errstate(divide="ignore"):
        level = np.log10(np.maximum(smap.radius, 1e-300))
    lim = max(1e-6, float(np.nanmax(np.abs(np.clip(level, -1, 1)))))
    mesh = ax.pcolormesh(smap.steps, smap.sigmas, level, cmap="RdBu_r", vmin=-lim, vmax=lim,
                         shading="auto")
    if np.nanmin(smap.radius) < 1.0 < np.nanmax(smap.radius):
        ax.contour(smap.steps, smap.sigmas, smap.radius, levels=[1.0], colors="k",
                   linewidths=1.2)
    fig.colorbar(mesh, ax=ax, label="log10 spectral radius (> 0: unstable)")
    for status, (mark, colour) in _STATUS_MARKS.items():
        pts = [(h, s) for s, h, st in measured if st == status]
        if pts:
            hs, ss = zip(*pts)
            ax.scatter(hs, ss, marker=mark, c=colour, s=30, label=f"measured: {status}",
                       edgecolors="k" if mark != "x" else None, linewidths=0.5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("communication step h [s]")
    ax.set_ylabel("sigma")
    ax.set_title(title or "sampled-data stability map (theory; line: rho = 1)")
    if measured:
        ax.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return fig


def _span(values: Sequence[float], default: tuple[float, float]) -> tuple[float, float]:
    v = [float(x) for x in values if x is not None and float(x) > 0]
    if not v:
        return default
    lo, hi = min(v), max(v)
    return lo / 2.0, hi * 2.0


def _numeric_axes(info: Mapping[str, Any], table: Mapping[str, list[Any]]) -> list[str]:
    paths = [a["path"] for a in info["sweep"]["axes"]]
    return [p for p in paths if p in table and _numeric([v for v in table[p] if v is not None])]


def write_sweep_plots(out_dir: Path | str, *, metric: str = "rms_e_m.max",
                      map_points: int = 200) -> list[Path]:
    """Write the sweep's figures into ``out_dir/plots/`` and return their paths.

    ``metric_vs_<axis>.png`` per numeric axis, ``heatmap.png`` over the first two numeric
    axes, and ``stability_map.png`` (``map_points`` x ``map_points``, spanning the swept
    sigma and h, measured outcomes overlaid when both are axes).

    Raises:
        ValueError: ``metric`` is not a column of the table.
    """
    out = Path(out_dir)
    info = json.loads((out / "sweep.json").read_text(encoding="utf-8"))
    table = read_table(out)
    if table.get("case") and metric not in table:
        numeric = [c for c, v in table.items() if _numeric([x for x in v if x is not None])]
        raise ValueError(f"no column {metric!r} in {out / 'sweep.parquet'} (numeric "
                         f"columns: {', '.join(numeric)})")
    written: list[Path] = []
    axes = _numeric_axes(info, table) if table.get("case") else []
    for axis in axes:
        fig = figure_metric_vs_axis(table, axis, metric)
        written.append(_save(fig, out / "plots" / f"metric_vs_{axis.replace('.', '_')}.png"))
    if len(axes) >= 2:
        written.append(_save(figure_heatmap(table, axes[0], axes[1], metric),
                             out / "plots" / "heatmap.png"))
    written.append(_save(_map_figure(info, table, map_points), out / "plots" / "stability_map.png"))
    return written


def _map_figure(info: Mapping[str, Any], table: Mapping[str, list[Any]], n: int) -> Any:
    reference = info["reference_scenario"]
    base = Path(info["base_scenario"])
    scenario = loads_scenario(reference, base_dir=base.parent, file=base.name,
                              allow_unstable=True).scenario
    sig_vals = table.get(SIGMA_PATH) or [scenario.controller.sigma]
    step_vals = table.get(STEP_PATH) or [scenario.simulation.communication_step]
    s_lo, s_hi = _span(sig_vals, (1.0, 100.0))
    h_lo, h_hi = _span(step_vals, (1e-3, 0.1))
    smap = stability_map(scenario, sigmas=np.geomspace(s_lo, s_hi, n),
                         steps=np.geomspace(h_lo, h_hi, n))
    measured = []
    statuses = table.get("status", [])
    for k, status in enumerate(statuses):
        s = table[SIGMA_PATH][k] if SIGMA_PATH in table else scenario.controller.sigma
        h = table[STEP_PATH][k] if STEP_PATH in table else scenario.simulation.communication_step
        if s is not None and h is not None and math.isfinite(float(s)) and math.isfinite(float(h)):
            measured.append((float(s), float(h), str(status)))
    title = f"stability map of case 0 ({info['sweep']['name']}); line: rho = 1"
    return figure_stability_map(smap, measured=measured, title=title)
