"""Cross-field checks of ``[[failures]]``: known agents, times on the run's grid, one
failure per agent, fields that belong to the chosen mode."""

from __future__ import annotations

import math
from collections.abc import Iterator

from ._format import LANDING_SPEED, CommunicationMode, FailureMode, Scenario
from ._grid import whole_steps

__all__ = ["failure_problems"]

Found = Iterator[tuple[str, str]]


def _on_grid(span: float, step: float) -> bool:
    return whole_steps(span, step) is not None


def failure_problems(sc: Scenario) -> Found:
    """Every problem of ``sc.failures`` as ``(path, message)``.

    A failure must name a known agent (once), happen at a communication point in
    [start_time, start_time + duration), and be detected ``detection_delay`` later on a
    communication point (a detection after the end is allowed: the agent is then never
    removed); ``landing_speed`` belongs to ``mode = "land"``.
    """
    communication = getattr(sc, "communication", None)
    if sc.failures and communication is not None and communication.mode is CommunicationMode.DECENTRALISED:
        yield ("failures", "are not supported with communication.mode = 'decentralised' yet: the "
               "per-link network does not remove a failed agent (use the base station)")
    sim = sc.simulation
    t0, t_end, h = sim.start_time, sim.start_time + sim.duration, sim.communication_step
    # a grid of more steps than a run can hold is the simulation's own problem: a failure
    # is not placed on it (every span / step would overflow)
    gridded = math.isfinite(sim.duration / h)
    agents = {a.name for a in sc.agents}
    first: dict[str, int] = {}
    for k, failure in enumerate(sc.failures):
        where = f"failures[{k}]"
        if failure.agent not in agents:
            yield f"{where}.agent", f"unknown agent {failure.agent!r}"
        elif failure.agent in first:
            yield (f"{where}.agent", f"agent {failure.agent!r} already fails at "
                   f"failures[{first[failure.agent]}] (one failure per agent)")
        first.setdefault(failure.agent, k)
        if not t0 <= failure.t < t_end:
            yield (f"{where}.t", f"must be inside the run, in [{t0:g}, {t_end:g}) s "
                   f"(got {failure.t:g})")
        elif gridded and not _on_grid(failure.t - t0, h):
            yield (f"{where}.t", f"must fall on a communication point (t0 + k*{h:g} s) "
                   f"(got {failure.t:g})")
        if gridded and not _on_grid(failure.detection_delay, h):
            yield (f"{where}.detection_delay", f"must be a whole number of communication "
                   f"steps of {h:g} s (got {failure.detection_delay:g})")
        if failure.mode is not FailureMode.LAND and failure.landing_speed != LANDING_SPEED:
            yield (f"{where}.landing_speed", f"is used only by mode = 'land' "
                   f"(got mode = '{failure.mode.value}')")
