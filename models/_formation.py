"""Lemma 3: formation weights ``eta = -L_f^-1 L_tau`` and their closed form.

Lemma 3 states ``eta_i = 1 g^T / sum(g)`` per group; that holds only when the pinning
of a group is rank one (every pinned agent sees the group's targets in the same
proportions).  ``eta`` is therefore always computed as ``-L_f^-1 L_tau`` and compared.

Cost: ``L_f`` is factorised sparse (its 1-norm condition number estimated from the
factors, Higham's block estimator with one column: deterministic), so a swarm of 16,384
agents on a sparse graph costs milliseconds; up to :data:`DENSE_SOLVE_MAX_AGENTS` agents
``eta`` itself is LAPACK's dense solve, the arithmetic every earlier result was computed
with (bit for bit), above it the sparse factors' solve (equal to 1e-12, not bit for bit:
the dense solve was minutes and gigabytes there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.linalg import LinearOperator, onenormest, splu

from ._graph import Topology, group_indices, laplacians

__all__ = ["FormationCheck", "SingularLaplacianError", "check_formation_weights",
           "formation_weights"]

FloatArray = NDArray[np.float64]
_ETA_TOL = 1e-9
_SINGULAR_COND = 1e12
DENSE_SOLVE_MAX_AGENTS = 2048
"""Up to this many agents ``eta`` is the dense LAPACK solve (0.14 s at 2048 agents), above
it the sparse one (a dense 16,384-agent ``L_f`` is 2 GiB)."""


class SingularLaplacianError(ValueError):
    """``L_f`` is singular (some group has no pinned agent or is disconnected)."""


def formation_weights(topology: Topology) -> FloatArray:
    """``eta = -L_f^-1 L_tau`` (m, tau): agent ``i`` tracks ``sum_k eta[i, k] r_k``.

    Raises :class:`SingularLaplacianError` when ``L_f`` is singular: its 1-norm condition
    number is above 1e12 or not finite.
    """
    lap = laplacians(topology)
    m = lap.L_f.shape[0]
    if m == 0:
        return np.zeros((0, lap.L_tau.shape[1]))
    cond, lu = _condition(lap.L_f)
    if not np.isfinite(cond) or cond > _SINGULAR_COND:
        raise SingularLaplacianError(
            f"L_f is singular (condition number {cond:.3g}): every group needs a pinned "
            "agent and a connected graph (Assumption 1)")
    if m <= DENSE_SOLVE_MAX_AGENTS:
        return -np.linalg.solve(lap.L_f.toarray(), lap.L_tau.toarray())
    return -lu.solve(lap.L_tau.toarray())


def _condition(L_f: sp.sparray) -> tuple[float, object]:
    """The 1-norm condition number of ``L_f`` (inf when singular) and its sparse LU factors
    (None when singular): ``||L_f||_1`` times scipy's ``onenormest`` of ``L_f^-1`` with one
    column (deterministic; a lower bound of the true value, in practice equal or within a
    small factor); a factorisation and a few solves at any agent count."""
    m = L_f.shape[0]
    A = sp.csc_array(L_f, dtype=float)
    try:
        lu = splu(A)
    except RuntimeError:  # "Factor is exactly singular"
        return float("inf"), None
    inverse = LinearOperator((m, m), matvec=lu.solve, rmatvec=lambda x: lu.solve(x, trans="T"),
                             dtype=float)
    with np.errstate(all="ignore"):
        inv_norm = float(onenormest(inverse, t=1))
    norm = float(abs(A).sum(axis=0).max())
    cond = norm * inv_norm
    return (cond if np.isfinite(cond) else float("inf")), lu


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
    group_of = {a: gi for gi, members in enumerate(topology.groups) for a in members}
    gains = np.zeros((len(topology.groups), len(topology.targets)))
    for p in topology.pins:  # in pin order: each group's sums as the per-group loop added them
        gains[group_of[p.agent], tidx[p.target]] += p.gain
    checks = []
    for gi, (name, members, ix) in enumerate(zip(topology.group_names, topology.groups,
                                                 group_indices(topology))):
        g = gains[gi]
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
