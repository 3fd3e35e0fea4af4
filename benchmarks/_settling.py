"""Whether a scenario's formation settles, shared by the figures of docs/realism.md
(``realism_figures.py``, ``decentral_figures.py``)."""

from __future__ import annotations

import numpy as np

from niswarm.orchestrator import loads_scenario, run_scenario

__all__ = ["SETTLED", "settles"]

SETTLED = 0.05  # m


def settles(data: dict) -> bool:
    """Whether the scenario ``data`` runs to completion with max_i ‖e_i‖ < SETTLED over
    t in [15, 25) s (before Exp 1's target moves)."""
    # a case the certificate calls unstable is a figure here (it does not settle), not an error
    result = run_scenario(loads_scenario(data, allow_unstable=True), allow_unstable=True)
    if not result.completed:
        return False
    rec = result.recording
    window = (rec.t >= 15.0) & (rec.t < 25.0)
    return bool(np.linalg.norm(rec.e[window], axis=2).max() < SETTLED)
