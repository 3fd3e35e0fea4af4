"""Lemma 3: formation weights ``eta = -L_f^-1 L_tau`` and their closed form.

Lemma 3 states ``eta_i = 1 g^T / sum(g)`` per group; that holds only when the pinning
of a group is rank one (every pinned agent sees the group's targets in the same
proportions).  ``eta`` is therefore always computed as ``-L_f^-1 L_tau`` and compared.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._graph import Topology, group_indices, laplacians

__all__ = ["FormationCheck", "SingularLaplacianError", "check_formation_weights",
           "formation_weights"]

FloatArray = NDArray[np.float64]
_ETA_TOL = 1e-9


class SingularLaplacianError(ValueError):
    """``L_f`` is singular (some group has no pinned agent or is disconnected)."""


def formation_weights(topology: Topology) -> FloatArray:
    """``eta = -L_f^-1 L_tau`` (m, tau): agent ``i`` tracks ``sum_k eta[i, k] r_k``.

    Raises :class:`SingularLaplacianError` when ``L_f`` is singular.
    """
    lap = laplacians(topology)
    L_f = lap.L_f.toarray()
    cond = np.linalg.cond(L_f) if L_f.size else 1.0
    if not np.isfinite(cond) or cond > 1e12:
        raise SingularLaplacianError(
            f"L_f is singular (condition number {cond:.3g}): every group needs a pinned "
            "agent and a connected graph (Assumption 1)")
    return -np.linalg.solve(L_f, lap.L_tau.toarray())


@dataclass(frozen=True, slots=True, eq=False)
class FormationCheck:
    """Lemma 3 for one group.

    ``eta``: the group's rows of ``-L_f^-1 L_tau`` (m_i, tau); ``closed_form``: Lemma 3's
    ``g / sum(g)`` (tau,) with ``g`` the group's pin gains summed per target;
    ``rows_agree``: all agents share one row (a common formation centre);
    ``matches_closed_form``: every row equals ``closed_form`` (to 1e-9).
    """

    group: str
    agents: tuple[str, ...]
    eta: FloatArray
    closed_form: FloatArray
    rows_agree: bool
    matches_closed_form: bool
    max_deviation: float
    message: str


def check_formation_weights(topology: Topology) -> tuple[FormationCheck, ...]:
    """Compare ``eta = -L_f^-1 L_tau`` with Lemma 3's ``1 g^T / sum(g)`` per group.

    Flags a group whose agents' rows differ (pinning not rank one: some pinned agent
    sees the group's targets in other proportions), since the group then has no
    common formation centre and the formation is not the paper's.
    """
    eta = formation_weights(topology)
    tidx = topology.target_index()
    checks = []
    for name, members, ix in zip(topology.group_names, topology.groups, group_indices(topology)):
        g = np.zeros(len(topology.targets))
        for p in topology.pins:
            if p.agent in members:
                g[tidx[p.target]] += p.gain
        closed = g / g.sum() if g.sum() > 0 else g
        rows = eta[ix]
        spread = float(np.max(np.abs(rows - rows[0])))
        dev = float(np.max(np.abs(rows - closed)))
        agree, match = spread <= _ETA_TOL, dev <= _ETA_TOL
        checks.append(FormationCheck(name, tuple(members), rows, closed, agree, match, dev,
                                     _eta_message(name, topology, rows, closed, agree, match)))
    return tuple(checks)


def _eta_message(name: str, topology: Topology, rows: FloatArray, closed: FloatArray,
                 agree: bool, match: bool) -> str:
    def fmt(row: FloatArray) -> str:
        clean = np.where(np.abs(row) < 1e-12, 0.0, row) + 0.0
        return "(" + ", ".join(f"{t}: {v:.6g}" for t, v in zip(topology.targets, clean)) + ")"

    if agree and match:
        return f"group '{name}': eta = {fmt(rows[0])} for every agent (Lemma 3 holds)"
    if agree:
        return (f"group '{name}': eta = {fmt(rows[0])} for every agent, but Lemma 3's "
                f"closed form gives {fmt(closed)} (targets shared across groups?)")
    per_agent = "; ".join(f"{a} {fmt(r)}" for a, r in
                          zip(topology.groups[topology.group_names.index(name)], rows))
    return (f"group '{name}': agents track different target mixtures ({per_agent}): "
            "pinning is not rank one, so the group has no common formation centre and "
            "Lemma 3's closed form does not hold")
