"""The sweep's table: one flat row per case, written as sweep.csv and sweep.parquet.

Columns (docs/sweep.md): ``case``, ``repeat``, one per axis path, ``seed``, ``status``,
``detail``, ``steps_completed``, ``n_steps``, ``spectral_radius`` (the certificate's
sampled-data spectral radius at the case's sigma and step, < 1: stable); per segment ``j`` between target events
``seg<j>.settle_<th>cm_s`` and ``seg<j>.peak_e_m``; ``max_e_m``; over agents
``rms_e_m.max``/``.mean``, ``final_e_m.max``, ``peak_xi_m.max``; per agent
``<agent>.rms_e_m``, ``.final_e_m``, ``.peak_xi_m``; then the run-dependent columns
``wall_time_s``, ``real_time_factor``, ``case_wall_s``, ``case_cpu_s``, ``worker``,
``attempts``.
Rows are sorted by case index, so the table never depends on completion order.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..results import write_bytes_atomic, write_text_atomic
from ._cases import Case

__all__ = ["RUN_DEPENDENT", "flat_row", "write_tables"]

RUN_DEPENDENT = ("wall_time_s", "real_time_factor", "case_wall_s", "case_cpu_s", "worker",
                 "attempts")


def _cm(threshold: str) -> str:
    return f"{float(threshold) * 100:g}cm"


def _metric_columns(metrics: Mapping[str, Any] | None) -> dict[str, Any]:
    if not metrics:
        return {}
    out: dict[str, Any] = {}
    for j, seg in enumerate(metrics["segments"]):
        for th, value in seg["settle_time_s"].items():
            out[f"seg{j}.settle_{_cm(th)}_s"] = value
        out[f"seg{j}.peak_e_m"] = seg["peak_e_norm_m"]
    agents: Mapping[str, Mapping[str, float]] = metrics["agents"]
    per = {"rms_e_m": "rms_e_norm_m", "final_e_m": "final_e_norm_m", "peak_xi_m": "peak_xi_norm_m"}
    out["rms_e_m.max"] = max(a["rms_e_norm_m"] for a in agents.values())
    out["rms_e_m.mean"] = math.fsum(a["rms_e_norm_m"] for a in agents.values()) / len(agents)
    out["final_e_m.max"] = max(a["final_e_norm_m"] for a in agents.values())
    out["peak_xi_m.max"] = max(a["peak_xi_norm_m"] for a in agents.values())
    for name, figures in agents.items():
        for column, key in per.items():
            out[f"{name}.{column}"] = figures[key]
    return out


def flat_row(case: Case, outcome: Mapping[str, Any]) -> dict[str, Any]:
    """One table row from a case and its outcome (see the module docstring)."""
    row: dict[str, Any] = {"case": case.index, "repeat": case.repeat}
    row |= {path: value for path, value in case.values}
    row |= {"seed": case.seed, "status": outcome["status"], "detail": outcome.get("detail", ""),
            "steps_completed": outcome.get("steps_completed"), "n_steps": outcome.get("n_steps"),
            "spectral_radius": outcome.get("spectral_radius")}
    row |= _metric_columns(outcome.get("metrics"))
    max_e = outcome.get("max_e_norm_m")
    row["max_e_m"] = None if max_e is None or math.isnan(max_e) else max_e
    row |= {k: outcome.get(k) for k in RUN_DEPENDENT}
    return row


def _columns(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Union of the rows' keys, run-dependent ones last, else in first-seen order."""
    seen: dict[str, None] = {}
    for row in rows:
        seen |= dict.fromkeys(k for k in row if k not in RUN_DEPENDENT)
    return list(seen) + list(RUN_DEPENDENT)


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def _csv(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    writer.writerows([[_cell(row.get(c)) for c in columns] for row in rows])
    return buffer.getvalue()


def _arrow_column(values: list[Any]) -> list[Any]:
    """Numbers stay numbers (ints become floats when mixed with floats); anything of
    mixed or nested type becomes its JSON text, so every column has one Arrow type."""
    present = [v for v in values if v is not None]
    if all(isinstance(v, bool) for v in present) or all(isinstance(v, str) for v in present):
        return values
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        if any(isinstance(v, float) for v in present):
            return [None if v is None else float(v) for v in values]
        return values
    return [None if v is None else json.dumps(v) for v in values]


def _parquet(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> bytes:
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = {c: _arrow_column([row.get(c) for row in rows]) for c in columns}
    table = pa.table({c: pa.array(v) for c, v in data.items()})
    sink = io.BytesIO()
    pq.write_table(table, sink)
    return sink.getvalue()


def write_tables(out_dir: Path, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write ``sweep.csv`` and ``sweep.parquet`` atomically, rows sorted by case index.

    Returns:
        The paths written.
    """
    ordered = sorted(rows, key=lambda r: r["case"])
    columns = _columns(ordered)
    write_text_atomic(out_dir / "sweep.csv", _csv(ordered, columns))
    write_bytes_atomic(out_dir / "sweep.parquet", _parquet(ordered, columns))
    return [out_dir / "sweep.csv", out_dir / "sweep.parquet"]
