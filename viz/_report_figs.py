"""Matplotlib figures as inline SVG, each with the axes geometry the page's time cursor needs.

The SVG is matplotlib's own (text kept as text, fixed hash salt so ids are stable, no
date metadata). ``axes`` maps data to SVG user units: for axes ``a`` and a data point
(x, y), ``X = W (x0 + w fx)``, ``Y = H (1 - y0 - h fy)`` with ``fx = (x - xlim0) /
(xlim1 - xlim0)`` (in log10 when ``xlog``), likewise ``fy``.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ._plots import freeze_layout

__all__ = ["SvgFigure", "figure_imag_n", "svg_figure"]

_VIEWBOX = re.compile(r'viewBox="0 0 ([0-9.]+) ([0-9.]+)"')
_METADATA = re.compile(r"\s*<metadata>.*?</metadata>", re.DOTALL)


@dataclass(frozen=True, slots=True)
class SvgFigure:
    """An ``<svg>`` element and its geometry (``width``, ``height`` in SVG units [pt])."""

    svg: str
    width: float
    height: float
    axes: tuple[dict[str, Any], ...]

    def geometry(self) -> dict[str, Any]:
        """JSON-ready geometry for the page script."""
        return {"W": self.width, "H": self.height, "axes": list(self.axes)}


def _axes_geometry(fig: Figure) -> tuple[dict[str, Any], ...]:
    out = []
    for ax in fig.axes:
        x0, y0, w, h = ax.get_position().bounds
        out.append({"x0": float(x0), "y0": float(y0), "w": float(w), "h": float(h),
                    "xlim": list(map(float, ax.get_xlim())), "ylim": list(map(float, ax.get_ylim())),
                    "xlog": ax.get_xscale() == "log", "ylog": ax.get_yscale() == "log"})
    return tuple(out)


def svg_figure(fig: Figure) -> SvgFigure:
    """Render ``fig`` to an inline ``<svg>`` (no XML prolog) with its axes geometry.

    The layout is frozen first (:func:`~niswarm.viz.freeze_layout`): the same axes positions
    as the figure's PNG, and no second layout when the figure is also saved as files.
    """
    freeze_layout(fig)
    buf = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "niswarm-report"}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    text = buf.getvalue()
    text = _METADATA.sub("", text[text.index("<svg"):], count=1)
    size = _VIEWBOX.search(text)
    if size is None:
        raise RuntimeError("matplotlib's SVG changed shape: no viewBox")
    return SvgFigure(text, float(size.group(1)), float(size.group(2)), _axes_geometry(fig))


def figure_imag_n(*, num: list[float], den: list[float], omega: NDArray[np.float64],
                  bands: list[tuple[float, float]]) -> Figure:
    """Im N(jω) against ω [rad/s] (log axis), gid 'imag-n'; failing ``bands`` shaded."""
    s = 1j * omega
    values = (np.polyval(np.asarray(num, dtype=float), s) / np.polyval(np.asarray(den, dtype=float), s)).imag
    fig = Figure(figsize=(6.4, 3.2), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(omega, values, color="#0072b2", linewidth=1.6, gid="imag-n", label="Im N(jω)")
    ax.axhline(0.0, color="0.3", linewidth=0.8)
    for lo, hi in bands:
        ax.axvspan(max(lo, omega[0]), min(hi, omega[-1]) if np.isfinite(hi) else omega[-1], color="crimson",
                   alpha=0.18, gid="imag-n-fail")
    ax.set_xscale("log")
    ax.set_xlim(omega[0], omega[-1])
    ax.set_xlabel("ω [rad/s]")
    ax.set_ylabel("Im N(jω)")
    ax.set_title("SNI: Im N(jω) < 0 for every ω > 0")
    ax.grid(True, which="both", alpha=0.3)
    return fig
