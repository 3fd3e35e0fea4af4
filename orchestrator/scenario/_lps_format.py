"""The ``[lps]`` section: Loco Positioning anchors, UWB ranges or range differences, their
errors, and the fixes made of them (issue 21 item 1; docs/scenario.md, docs/realism.md).

Frozen records like every other section (``_format.py`` re-exports them).  The firmware
figures are bitcraze crazyflie-firmware 2a18fc29 and lps-node-firmware (``niswarm.models``'
``_lps`` module cites each).
"""

from __future__ import annotations

import enum

from pydantic import Field

from ._records import Record as _Record
from ._records import Vec3

__all__ = ["DEFAULT_ANCHORS", "Anchor", "FixBias", "Lps", "LpsMode"]

DEFAULT_ANCHORS: tuple[tuple[float, float, float], ...] = (
    (-4.0, -3.0, 0.15), (4.0, -3.0, 2.85), (4.0, 3.0, 0.15), (-4.0, 3.0, 2.85),
    (-4.0, -3.0, 2.85), (4.0, -3.0, 0.15), (4.0, 3.0, 2.85), (-4.0, 3.0, 0.15),
)
"""The default layout [m]: 8 anchors in a box, 4 near the floor and 4 near the ceiling at
the corners of the room (Bitcraze's documented set-up for 8 anchors).  The room, 8 x 6 x 3 m
around the origin, is ours: sized so that the shipped scenarios' flights (x in -3.5 .. 3,
y in -2 .. 2, z around 1 m) stay inside the anchors' hull.  The ids alternate floor and
ceiling (ours too): TDoA2 pairs consecutive ids (anchor n with anchor n - 1), and a floor
anchor next to a ceiling one gives every pair a vertical baseline (with 0-3 on the floor
and 4-7 at the ceiling, 6 of the 8 pairs are level and the VDOP triples)."""


class LpsMode(enum.StrEnum):
    """What the Loco Positioning deck measures (``lps.mode``).

    ``none``: no UWB model (the fixes are ``[measurement]``'s white noise, optionally with
    ``lps.fix_bias``).  ``twr``: two-way ranges to each anchor in turn.  ``tdoa2``: range
    differences from the anchors' fixed TDMA schedule.  ``tdoa3``: range differences from
    anchors sending at random times.
    """

    NONE = "none"
    TWR = "twr"
    TDOA2 = "tdoa2"
    TDOA3 = "tdoa3"


class Anchor(_Record):
    """One anchor: ``position`` is the surveyed position [m] (what the agents are given);
    the anchor really sits at ``position + survey_error``.  Without ``survey_error`` the
    error is drawn N(0, ``lps.survey_error_std``²) per axis from the run's seeded stream."""

    position: Vec3 = Field(description="surveyed position [m], what the agents believe")
    survey_error: Vec3 | None = Field(None, description="true minus surveyed position [m]; "
                                      "default: drawn with lps.survey_error_std")


class FixBias(_Record):
    """A first-order Gauss-Markov bias on the 3-D fixes of ``[measurement]`` (``lps.mode =
    "none"`` only): per agent and axis b_{k+1} = phi b_k + sqrt(1 - phi²) std w_k,
    phi = exp(-h / time_constant), b_0 ~ N(0, std²): a slowly moving, correlated fix error
    that no filter removes (what the white-fix model hides)."""

    std: float = Field(0.0, ge=0, description="stationary std per axis [m]; 0: none")
    time_constant: float = Field(10.0, gt=0, description="correlation time [s]")


class Lps(_Record):
    """The Loco Positioning System of every agent (docs/realism.md gives every source).

    The deck's measurements (``mode``) of each agent are made from its true position and
    the anchors' true positions, with white noise ``range_noise_std`` (default the
    firmware's: TDoA 0.15 m, TWR 0.25 m), packet loss, and non-line-of-sight excess paths:
    each anchor-agent line is blocked (NLOS) a fraction ``nlos_probability`` of the time,
    in episodes of ``nlos_mean_duration`` seconds on average (0: independently at every
    communication step); a measurement over a blocked line is longer by a Lomax (Pareto
    II) draw of ``nlos_scale`` and tail index ``nlos_shape``.  At every communication
    point each agent's fix is the Gauss-Newton least-squares position of the latest
    measurement of every slot no older than ``fix_window`` against the *surveyed*
    anchors, dropping measurements whose residual is beyond ``fix_gate`` standard
    deviations; a failed fix holds the last one.
    """

    mode: LpsMode = LpsMode.NONE
    anchors: tuple[Anchor, ...] = Field((), description="the layout; empty: the default 8-anchor box")
    survey_error_std: float = Field(0.0, ge=0, le=10, description="[m] per axis, drawn per anchor")
    range_noise_std: float | None = Field(None, gt=0, le=10, description="[m]; default TDoA 0.15, TWR 0.25")
    twr_rate: float = Field(400.0, gt=0, le=10000, description="twr: rangings per second per agent [Hz]")
    packet_loss: float = Field(0.0, ge=0, lt=1, description="P(an anchor packet or a ranging is lost)")
    nlos_probability: float = Field(0.0, ge=0, lt=1, description="fraction of time a line is blocked")
    nlos_mean_duration: float = Field(0.0, ge=0, description="[s] mean NLOS episode; 0: white")
    nlos_scale: float = Field(0.3, gt=0, le=100, description="[m] Lomax scale of the excess path")
    nlos_shape: float = Field(2.5, gt=0, le=100, description="Lomax tail index (> 2: finite variance)")
    twr_filter: bool = Field(True, description="twr: the tag's 4-sigma filter over 32 ranges")
    fix_window: float = Field(0.02, gt=0, le=10, description="[s] oldest measurement a fix uses")
    fix_gate: float = Field(4.0, ge=0, description="drop residuals beyond this many std; 0: none")
    fix_bias: FixBias = FixBias()
