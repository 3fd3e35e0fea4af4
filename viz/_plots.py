"""Paper-style figures (matplotlib, object API only: no pyplot, no global state).

- XY trajectories with start circles, end triangles and target stars (paper Fig. 7a / 9a)
- ‖ξ_i(t)‖ per agent (Fig. 7b / 9b)
- ‖e_i(t)‖ on a log axis with the 5 cm and 1 cm lines
- eigenvalue loci of L_ii ⊗ N(s)/s² along s = jω with the critical point 1/σ (Fig. 4b)
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.layout_engine import ConstrainedLayoutEngine, TightLayoutEngine
from numpy.typing import NDArray

from niswarm.orchestrator.results import write_bytes_atomic

from ._recording import Recording
from ._style import group_hex

__all__ = [
    "figure_trajectories",
    "figure_xi",
    "figure_errors",
    "figure_eigenvalue_loci",
    "plot_run",
    "plot_eigenvalue_loci",
    "loci_frequencies",
    "freeze_layout",
    "run_figures",
    "plot_figures",
    "plot_stems",
    "save_figure",
    "ERROR_LINES",
    "SAVE_DPI",
]

ERROR_LINES: tuple[tuple[float, str], ...] = ((0.05, "5 cm"), (0.01, "1 cm"))
_STYLES = ("-", "--", "-.", ":")
_FORMATS = frozenset({"png", "svg", "pdf"})
SAVE_DPI = 150.0  # raster resolution of the saved figures; their layout is computed at it


def _text(s: str) -> str:
    """Plain text for matplotlib (a '$' would start mathtext)."""
    return s.replace("$", r"\$")


def _agent_style(recording: Recording, i: int) -> dict[str, object]:
    g = int(recording.groups[i])
    rank = int(np.flatnonzero(recording.group_members(g) == i)[0])
    return {"color": group_hex(g), "linestyle": _STYLES[rank % len(_STYLES)]}


def _agent_label(recording: Recording, i: int) -> str:
    return _text(f"{recording.agents[i]} ({recording.group_names[int(recording.groups[i])]})")


def figure_trajectories(recording: Recording) -> Figure:
    """XY trajectories [m]: one line per agent (gid 'traj:<agent>'), targets dashed (gid 'target:<name>')."""
    fig = Figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.add_subplot()
    for i in range(recording.m):
        style = _agent_style(recording, i)
        xy = recording.y[:, i, :2]
        ax.plot(xy[:, 0], xy[:, 1], label=_agent_label(recording, i), gid=f"traj:{recording.agents[i]}", **style)
        ax.plot(*xy[0], marker="o", markersize=7, color=style["color"], linestyle="none", fillstyle="none")
        ax.plot(*xy[-1], marker="^", markersize=8, color=style["color"], linestyle="none")
    for k, name in enumerate(recording.targets):
        rk = recording.r[:, k, :2]
        ax.plot(rk[:, 0], rk[:, 1], color="0.35", linestyle=(0, (2, 2)), linewidth=1.0, gid=f"target:{name}")
        ax.plot(*rk[-1], marker="*", markersize=15, color="gold", markeredgecolor="0.2", linestyle="none")
        if np.linalg.norm(rk[-1] - rk[0]) > 0.01:  # a moving target: hollow star where it started
            ax.plot(*rk[0], marker="*", markersize=12, color="0.35", fillstyle="none", linestyle="none")
        ax.annotate(_text(name), rk[-1], textcoords="offset points", xytext=(6, 6), fontsize=9)
    ax.plot([], [], marker="o", color="0.3", fillstyle="none", linestyle="none", label="start")
    ax.plot([], [], marker="^", color="0.3", linestyle="none", label="end")
    ax.plot([], [], marker="*", color="gold", markeredgecolor="0.2", markersize=12, linestyle="none", label="target")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (east)")
    ax.set_ylabel("y [m] (north)")
    ax.set_title(_text(f"{recording.title}: trajectories"))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    return fig


def _norm_figure(recording: Recording, values: NDArray[np.float64], *, ylabel: str, title: str, gid: str) -> Figure:
    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    norms = np.linalg.norm(values, axis=-1)
    failed = recording.failed_at if recording.failed_at is not None else np.full(recording.m, np.nan)
    for i in range(recording.m):
        # a failed agent's line ends at its failure, marked x (its error after means nothing)
        upto = recording.t < failed[i] if np.isfinite(failed[i]) else slice(None)
        label = _agent_label(recording, i) + (" failed" if np.isfinite(failed[i]) else "")
        line, = ax.plot(recording.t[upto], norms[upto, i], label=label,
                        gid=f"{gid}:{recording.agents[i]}", **_agent_style(recording, i))
        if np.isfinite(failed[i]) and np.any(upto):
            last = int(np.flatnonzero(upto)[-1])
            ax.plot(recording.t[last], norms[last, i], marker="x", markersize=8, color=line.get_color(),
                    linestyle="none", gid=f"failed:{recording.agents[i]}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_xlim(recording.t[0], recording.t[-1])
    ax.set_title(_text(f"{recording.title}: {title}"))
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right", ncols=2)
    return fig


def figure_xi(recording: Recording) -> Figure:
    """‖ξ_i(t)‖ [m] per agent (gid 'xi:<agent>')."""
    return _norm_figure(recording, recording.xi, ylabel=r"$\|\xi_i(t)\|$ [m]", title="controller input norm", gid="xi")


def figure_errors(recording: Recording) -> Figure:
    """‖e_i(t)‖ [m] per agent on a log axis (gid 'err:<agent>') with the 5 cm and 1 cm lines."""
    fig = _norm_figure(recording, recording.e, ylabel=r"$\|e_i(t)\|$ [m]", title="tracking error", gid="err")
    ax = fig.axes[0]
    ax.set_yscale("log")
    for level, label in ERROR_LINES:
        ax.axhline(level, color="0.25", linewidth=0.9, linestyle=(0, (5, 3)), gid=f"level:{label}")
        ax.annotate(label, (recording.t[-1], level), textcoords="offset points", xytext=(-4, 3), fontsize=8,
                    ha="right")
    return fig


def freeze_layout(fig: Figure, *, dpi: float = SAVE_DPI) -> Figure:
    """Run ``fig``'s constrained layout once, as a save at ``dpi`` would, and keep it.

    Every later save (PNG, SVG, the report's inline SVG) then draws with these axes
    positions instead of solving the layout again (about as costly as a whole draw).
    The result is the layout the first save at ``dpi`` would compute, so a PNG saved at
    ``dpi`` is byte-identical to one saved without freezing.  Idempotent; returns ``fig``.
    """
    if not isinstance(fig.get_layout_engine(), (ConstrainedLayoutEngine, TightLayoutEngine)):
        return fig  # no layout engine, or frozen already
    screen_dpi = fig.dpi
    fig.set_dpi(dpi)
    try:
        fig.draw_without_rendering()
    finally:
        fig.set_dpi(screen_dpi)
    fig.set_layout_engine("none")
    return fig


def save_figure(fig: Figure, stem: Path, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write ``fig`` (layout frozen first) as ``stem`` + '.<fmt>' for each format, atomically.

    Returns:
        The files written, in ``formats`` order.
    """
    formats = _check_formats(formats)
    freeze_layout(fig)
    paths = []
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=SAVE_DPI)
        data = buf.getvalue()
        path = stem.with_name(f"{stem.name}.{fmt}")
        write_bytes_atomic(path, data)
        paths.append(path)
    return paths


def _check_formats(formats: Sequence[str]) -> tuple[str, ...]:
    if isinstance(formats, str) or not formats:
        raise ValueError(f"'formats' must be a non-empty sequence of {sorted(_FORMATS)} (got {formats!r})")
    bad = [f for f in formats if f not in _FORMATS]
    if bad:
        raise ValueError(f"'formats' entries must be in {sorted(_FORMATS)} (got {bad})")
    return tuple(formats)


def run_figures(recording: Recording) -> dict[str, Figure]:
    """The run's time-series figures by file stem: ``trajectories_xy``, ``xi_norm``, ``tracking_error``."""
    return {"trajectories_xy": figure_trajectories(recording), "xi_norm": figure_xi(recording),
            "tracking_error": figure_errors(recording)}


def loop_block(group: Mapping[str, Any]) -> np.ndarray:
    """A ``run.json["loop"]`` group's dense L_ii: its ``L_ii``, or the ``L_ii_sparse`` entries
    (``size``, ``rows``, ``cols``, ``values``) a large group is written as."""
    if "L_ii" in group:
        return np.array(group["L_ii"], dtype=float)
    sparse = group["L_ii_sparse"]
    block = np.zeros((int(sparse["size"]),) * 2)
    block[np.asarray(sparse["rows"], dtype=np.intp), np.asarray(sparse["cols"], dtype=np.intp)] = sparse["values"]
    return block


def _loci_from_loop(loop: Mapping[str, Any]) -> Figure:
    return figure_eigenvalue_loci(
        blocks=[loop_block(g) for g in loop["groups"]], num=loop["num"], den=loop["den"],
        sigma=float(loop["sigma"]), group_names=[str(g["name"]) for g in loop["groups"]])


def plot_stems(loop: Mapping[str, Any] | None) -> tuple[str, ...]:
    """The file stems :func:`plot_figures` makes for a run whose ``run.json["loop"]`` is ``loop``."""
    with_loci = isinstance(loop, Mapping) and bool(loop.get("groups"))
    return ("trajectories_xy", "xi_norm", "tracking_error") + (("eigenvalue_loci",) if with_loci else ())


def plot_figures(recording: Recording, loop: Mapping[str, Any] | None, *,
                 only: Sequence[str] | None = None) -> dict[str, Figure]:
    """Every figure of a run by file stem (:func:`plot_stems`): :func:`run_figures`, and
    ``eigenvalue_loci`` when ``loop`` (``run.json["loop"]``: ``num``, ``den``, ``sigma``,
    ``groups`` with ``name`` and ``L_ii`` or ``L_ii_sparse``) names at least one group; ``only``: just these stems."""
    builders = {"trajectories_xy": lambda: figure_trajectories(recording), "xi_norm": lambda: figure_xi(recording),
                "tracking_error": lambda: figure_errors(recording), "eigenvalue_loci": lambda: _loci_from_loop(loop)}
    return {stem: builders[stem]() for stem in plot_stems(loop) if only is None or stem in only}


def plot_run(recording: Recording, out_dir: Path, *, formats: Sequence[str] = ("png", "svg")) -> list[Path]:
    """Write trajectories_xy, xi_norm and tracking_error figures into ``out_dir``; return the files."""
    formats = _check_formats(formats)
    out_dir = Path(out_dir)
    paths: list[Path] = []
    for stem, fig in run_figures(recording).items():
        paths += save_figure(fig, out_dir / stem, formats)
    return paths


def loci_frequencies(*, num_points: int = 1500, w_min: float = 1e-2, w_max: float = 1e3) -> NDArray[np.float64]:
    """Positive frequencies ω [rad/s], log-spaced; the loci use ±ω."""
    return np.logspace(np.log10(w_min), np.log10(w_max), num_points)


def _check_loci_inputs(
    blocks: Sequence[NDArray[np.float64]], num: Sequence[float], den: Sequence[float], sigma: float,
    group_names: Sequence[str],
) -> list[NDArray[np.float64]]:
    if not (np.isfinite(sigma) and sigma > 0.0):
        raise ValueError(f"'sigma' must be > 0 (got {sigma!r})")
    if len(blocks) == 0 or len(blocks) != len(group_names):
        raise ValueError(f"'blocks' and 'group_names' must be non-empty and equally long (got {len(blocks)} and "
                         f"{len(group_names)})")
    if len(den) == 0 or den[0] == 0.0 or len(num) > len(den):
        raise ValueError(f"'num'/'den' must describe a proper N(s) with a nonzero leading denominator (got "
                         f"num={list(num)}, den={list(den)})")
    out = []
    for i, block in enumerate(blocks):
        arr = np.asarray(block, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
            raise ValueError(f"'blocks[{i}]' must be a non-empty square matrix (got shape {arr.shape})")
        out.append(arr)
    return out


def figure_eigenvalue_loci(
    *, blocks: Sequence[NDArray[np.float64]], num: Sequence[float], den: Sequence[float], sigma: float,
    group_names: Sequence[str], omega: NDArray[np.float64] | None = None,
) -> Figure:
    """One panel per group: loci of eig(L_ii)·N(jω)/(jω)² for ω ∈ ±omega (gid 'locus:<group>:<k>').

    The line data is ordered ω = -omega[::-1] ... +omega (complex values as x = Re, y = Im);
    the critical point (1/σ, 0) has gid 'critical:<group>'.
    """
    mats = _check_loci_inputs(blocks, num, den, sigma, group_names)
    w = loci_frequencies() if omega is None else np.asarray(omega, dtype=np.float64)
    s = 1j * np.concatenate([-w[::-1], w])
    g = np.polyval(np.asarray(num, dtype=np.float64), s) / np.polyval(np.asarray(den, dtype=np.float64), s) / s**2
    fig = Figure(figsize=(5.0 * len(mats), 4.6), layout="constrained")
    axes = fig.subplots(1, len(mats), squeeze=False)[0]
    reach = 6.0 / sigma
    for gi, (ax, mat, name) in enumerate(zip(axes, mats, group_names, strict=True)):
        lam = np.sort_complex(np.linalg.eigvals(mat))
        for k, lk in enumerate(lam):
            rho = lk * g
            ax.plot(rho.real, rho.imag, color=group_hex(gi), linewidth=1.3, gid=f"locus:{name}:{k}",
                    linestyle=_STYLES[k % len(_STYLES)],
                    label=_text(f"λ{k + 1} = {lk.real:.4g}" + (f"{lk.imag:+.3g}j" if abs(lk.imag) > 1e-12 else "")))
        ax.plot([1.0 / sigma], [0.0], marker="x", markersize=10, markeredgewidth=2, color="crimson",
                linestyle="none", gid=f"critical:{name}", label=_text(f"1/σ = {1.0 / sigma:.4g}"))
        ax.axhline(0.0, color="0.5", linewidth=0.6)
        ax.axvline(0.0, color="0.5", linewidth=0.6)
        ax.set_xlim(-reach, reach)
        ax.set_ylim(-reach, reach)
        ax.set_aspect("equal")
        ax.set_xlabel("Re ρ(jω)")
        ax.set_ylabel("Im ρ(jω)")
        ax.set_title(_text(f"{name}: eig loci of L_ii ⊗ N(s)/s²"))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    return fig


def plot_eigenvalue_loci(
    *, blocks: Sequence[NDArray[np.float64]], num: Sequence[float], den: Sequence[float], sigma: float,
    out: Path, group_names: Sequence[str], formats: Sequence[str] = ("png", "svg"),
) -> list[Path]:
    """Write the eigenvalue-loci figure (paper Fig. 4b) as ``out`` + '.<fmt>' for each format.

    blocks: each L_ii, dense (m_i, m_i); num/den: N(s) polynomial coefficients, highest
    power first (e.g. N(s) = -(s+1)/(s+10): num=[-1, -1], den=[1, 10]); sigma > 0.
    A suffix on ``out`` (e.g. 'loci.png') is replaced.
    """
    formats = _check_formats(formats)
    fig = figure_eigenvalue_loci(blocks=blocks, num=num, den=den, sigma=sigma, group_names=group_names)
    out = Path(out)
    return save_figure(fig, out.with_suffix("") if out.suffix in {f".{f}" for f in _FORMATS} else out, formats)
