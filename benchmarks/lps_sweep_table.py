"""The table of an LPS sweep (``sweeps/lps_noise.toml``, ``sweeps/lps_noise_exp2.toml``) as
docs/realism.md prints it, from a sweep folder run with ``--keep metrics``.

Per case (its axis values, in case order): per group the steady RMS ‖e‖
(``metrics.json["groups"][g]["segments"][0]``: the second half of the first segment, the
group's agents), then over all agents the fix's RMS ‖error‖ (``lps.agents[*].fix_error``,
the root mean square over the agents), the largest per-agent ‖mean fix error‖ (the fix's
bias), failed fixes, the measurements the fix's gate dropped, the fixes the estimator's
gate dropped (``estimator.rejected``) and the agents that crashed into the ground.

Run: ``python benchmarks/lps_sweep_table.py SWEEP_DIR`` (after
``niswarm sweep sweeps/lps_noise.toml --out SWEEP_DIR --keep metrics``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

AXES = ("lps.range_noise_std", "lps.nlos_probability", "lps.survey_error_std")


def _cells(row: dict[str, Any], metrics: dict[str, Any]) -> list[str]:
    noise, nlos, survey = (float(row[a]) for a in AXES)
    cells = [f"{noise:g} m", f"{100 * nlos:g} %", f"{100 * survey:g} cm"]
    for g in metrics["groups"].values():  # null (NaN): every agent of the group had crashed
        rms = g["segments"][0]["rms_e_norm_m"]
        cells.append("—" if rms is None else f"{100 * rms:.2f} cm")
    agents = metrics["lps"]["agents"].values()
    fix_rms = np.sqrt(np.mean([a["fix_error"]["rms_norm_m"] ** 2 for a in agents]))
    bias = max(float(np.linalg.norm(a["fix_error"]["mean_m"])) for a in agents)
    crashes = metrics.get("crashes") or []
    cells += [f"{100 * fix_rms:.1f} cm", f"{100 * bias:.1f} cm", str(metrics["lps"]["failed"]),
              str(metrics["lps"]["rejected_gate"]), str(metrics["estimator"]["rejected"]),
              ", ".join(f"{c['agent']} at {c['t_crash_s']:g} s" for c in crashes) or "—"]
    return cells


def table(folder: Path) -> str:
    """The markdown table of the sweep in ``folder``."""
    rows = [json.loads(line)["row"] for line in (folder / "rows.jsonl").read_text().splitlines() if line.strip()]
    rows = {int(r["case"]): r for r in rows}  # the last line of a case wins
    lines = []
    for case in sorted(rows):
        metrics = json.loads((folder / "cases" / f"{case:06d}" / "metrics.json").read_text())
        if not lines:
            groups = [f"group {g} steady RMS ‖e‖" for g in metrics["groups"]]
            head = ["noise", "NLOS", "survey", *groups, "fix RMS ‖err‖", "largest mean fix error",
                    "failed", "gated", "estimator gated", "crashed"]
            lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines.append("| " + " | ".join(_cells(rows[case], metrics)) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(table(Path(sys.argv[1])))
