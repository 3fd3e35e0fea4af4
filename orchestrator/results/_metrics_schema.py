"""The types of ``metrics.json`` and its JSON Schema.

The records here are written from the code that fills them (``compute_metrics`` for the
figures of the recording, ``failure_metrics`` for the ``failures`` block, ``merge_stage_metrics``
for the per-agent counts the stages add); each stage's own block is typed beside the stage
(``niswarm.orchestrator.stages``, its :class:`~niswarm.orchestrator.stages.Feature`'s
``metrics_blocks``) and joined in by :func:`metrics_model`.

A figure that is not finite (an overflowed error norm, the RMS of no samples) is written as
``null`` and named in ``non_finite`` (``write_json``), so every float figure is
``number | null``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model

__all__ = ["AgentFigures", "BrokenAssumption", "FailureEntry", "GroupFigures", "GroupSegment",
           "RunMetrics", "Segment", "Steady", "metrics_model"]

Figure = float | None  # null: not finite (see ``non_finite``)


class _Record(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Steady(_Record):
    """‖e‖ over a segment's steady window (its second half) [m]."""

    rms_e_norm_m: Figure
    p95_e_norm_m: Figure


class Segment(_Record):
    """One segment between target events: max over agents of ‖e_i‖."""

    t_start: float = Field(description="[s] the segment's start (an event time or t0)")
    t_end: float = Field(description="[s] the next event (the last segment: the last sample)")
    settle_time_s: dict[str, Figure] = Field(
        description="threshold [m] (as text) -> first time max_i ‖e_i‖ stays below it [s]; null: never")
    peak_e_norm_m: Figure
    t_peak_s: Figure


class AgentFigures(BaseModel):
    """One agent's figures; the stages' per-agent counts (``packets_lost``, ``commands_lost``,
    a user stage's) are added beside them as integers."""

    model_config = ConfigDict(extra="allow", frozen=True)
    __pydantic_extra__: dict[str, int] = Field(init=False)

    final_e_norm_m: Figure
    rms_e_norm_m: Figure
    peak_xi_norm_m: Figure
    steady: list[Steady] = Field(description="one per segment")
    saturation_time_s: Figure = Field(None, description="[s] commands beyond the plant's limits "
                                                        "(plants with limits only)")
    failed_at_s: float | None = Field(None, description="[s] the agent failed here (its figures end there)")


class GroupSegment(_Record):
    """One segment of one group: its steady window and the settle time of the moving average."""

    steady_from_s: float
    rms_e_norm_m: Figure
    p95_e_norm_m: Figure
    ma_settle_time_s: dict[str, Figure]


class GroupFigures(BaseModel):
    """One group's figures; the stages' per-agent counts summed over its agents beside them."""

    model_config = ConfigDict(extra="allow", frozen=True)
    __pydantic_extra__: dict[str, int] = Field(init=False)

    agents: list[str]
    segments: list[GroupSegment]
    saturation_time_s: Figure = None
    agents_remaining: list[str] | None = Field(None, description="with failures: who flies at the end")


class BrokenAssumption(_Record):
    assumption: int
    subject: str
    message: str


class FailureEntry(_Record):
    """One agent failure (``failures``, what :func:`failure_metrics` writes): when, and what
    the certificate of the graph that remained found at its detection."""

    agent: str
    mode: Literal["motor-stop", "land"]
    t_failure_s: float
    detection_delay_s: float
    t_detected_s: float
    detected: bool = Field(description="False when the run ended before the detection")
    landing_speed_m_s: float | None = None
    removed: list[str] | None = None
    remaining: list[str] | None = None
    ok: bool | None = None
    assumptions_broken: list[BrokenAssumption] | None = None
    problems: list[str] | None = None
    spectral_radius: Figure = None
    certificate: dict[str, Any] | None = Field(
        None, description="the remaining graph's certificate, as `niswarm check --json` prints it")
    t_ground_s: Figure = Field(description="[s] it reached the ground; null: not in the recording")
    ground_speed_m_s: Figure


class RunMetrics(BaseModel):
    """``metrics.json``: the figures of the recording and each stage's block (see
    ``docs/orchestrator.md``).  Blocks of stages niswarm does not know (a user's) are any
    JSON under their own key."""

    model_config = ConfigDict(extra="allow", frozen=True, title="niswarm metrics.json")

    thresholds_m: list[float]
    segments: list[Segment]
    agents: dict[str, AgentFigures]
    groups: dict[str, GroupFigures]
    moving_average_s: float
    samples: int = Field(ge=1)
    complete: bool = Field(description="the run completed (else: the figures of the steps done)")
    non_finite: dict[str, Literal["nan", "inf", "-inf"]] | None = Field(
        None, description="path of each figure written as null -> what it was")


def metrics_model(blocks: Mapping[str, Any]) -> type[RunMetrics]:
    """:class:`RunMetrics` with the stages' ``blocks`` (key -> the block's type) as optional
    fields: the model whose JSON Schema is ``niswarm schema --metrics``.

    Raises:
        ValueError: when a block's key is already a field of the figures.
    """
    taken = sorted(set(blocks) & set(RunMetrics.model_fields))
    if taken:
        raise ValueError(f"metrics blocks {taken} clash with the figures of metrics.json")
    fields: dict[str, Any] = {key: (kind | None, None) for key, kind in blocks.items()}
    return create_model("Metrics", __base__=RunMetrics, **fields)
