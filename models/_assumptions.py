"""The paper's Assumptions 1-3 (Section III) on a :class:`Topology`.

* Assumption 1, per group: undirected and connected inside, at least one pinned agent,
  hence ``L_ii > 0``;
* Assumption 2: no cycle among groups, hence ``L_f`` block lower triangular under a
  topological order of the groups (returned);
* Assumption 3: every off-diagonal block ``L_ij`` has zero row sums (failures name the
  agent whose row does not).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from ._graph import Topology, group_indices, laplacians

__all__ = ["Assumption", "AssumptionReport", "AssumptionResult", "check_assumptions"]

FloatArray = NDArray[np.float64]
_ROW_SUM_TOL = 1e-12


class Assumption(enum.Enum):
    """The paper's Assumptions 1-3 (Section III)."""

    CONNECTED_AND_PINNED = 1
    NO_GROUP_CYCLE = 2
    ZERO_ROW_SUMS = 3


@dataclass(frozen=True, slots=True)
class AssumptionResult:
    """One check: ``subject`` names the group, agent or group pair it is about."""

    assumption: Assumption
    ok: bool
    subject: str
    message: str
    value: float | None = None


@dataclass(frozen=True, slots=True)
class AssumptionReport:
    """All results; ``group_order`` is a topological order of groups (None if cyclic)."""

    results: tuple[AssumptionResult, ...]
    group_order: tuple[str, ...] | None

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def of(self, assumption: Assumption) -> tuple[AssumptionResult, ...]:
        return tuple(r for r in self.results if r.assumption is assumption)


def check_assumptions(topology: Topology) -> AssumptionReport:
    """Check Assumption 1 per group, Assumption 2 and Assumption 3 per coupled row."""
    L_f = laplacians(topology).L_f.toarray()
    groups = group_indices(topology)
    results = [_assumption1(topology, name, ix, L_f)
               for name, ix in zip(topology.group_names, groups)]
    order, result2 = _assumption2(topology)
    results.append(result2)
    results += _assumption3(topology, L_f, groups)
    return AssumptionReport(tuple(results), order)


def _assumption1(topology: Topology, name: str, ix: NDArray[np.intp],
                 L_f: FloatArray) -> AssumptionResult:
    members = set(topology.groups[topology.group_names.index(name)])
    local = {a: k for k, a in enumerate(topology.groups[topology.group_names.index(name)])}
    rows = [local[e.a] for e in topology.undirected if e.a in members]
    cols = [local[e.b] for e in topology.undirected if e.a in members]
    adj = sp.coo_array((np.ones(len(rows)), (rows, cols)), shape=(len(ix), len(ix)))
    n_comp, labels = connected_components(adj, directed=False)
    pinned = sorted({p.agent for p in topology.pins if p.agent in members})
    lam_min = float(np.linalg.eigvalsh(L_f[np.ix_(ix, ix)])[0])
    problems = []
    if n_comp > 1:
        parts = [[a for a, k in local.items() if labels[k] == c] for c in range(n_comp)]
        problems.append(f"not connected inside ({n_comp} parts: {parts})")
    if not pinned:
        problems.append("no agent is pinned to a target")
    if lam_min <= 1e-12 * max(1.0, float(np.max(np.abs(L_f)))):
        problems.append(f"L_ii is not positive definite (smallest eigenvalue {lam_min:.6g})")
    if problems:
        return AssumptionResult(Assumption.CONNECTED_AND_PINNED, False, name,
                                f"group '{name}': " + "; ".join(problems), lam_min)
    return AssumptionResult(Assumption.CONNECTED_AND_PINNED, True, name,
                            f"group '{name}': connected, pinned at {pinned}, "
                            f"L_ii > 0 (smallest eigenvalue {lam_min:.6g})", lam_min)


def _assumption2(topology: Topology) -> tuple[tuple[str, ...] | None, AssumptionResult]:
    group_of = topology.group_of()
    names = topology.group_names
    succ: dict[str, set[str]] = {n: set() for n in names}
    for e in topology.directed:
        succ[group_of[e.source]].add(group_of[e.sink])
    indeg = {n: 0 for n in names}
    for n in names:
        for s in succ[n]:
            indeg[s] += 1
    order: list[str] = []
    ready = [n for n in names if indeg[n] == 0]
    while ready:
        n = ready.pop(0)
        order.append(n)
        for s in sorted(succ[n], key=names.index):
            indeg[s] -= 1
            if indeg[s] == 0:
                ready.append(s)
    if len(order) < len(names):
        cyclic = [n for n in names if n not in order]
        return None, AssumptionResult(
            Assumption.NO_GROUP_CYCLE, False, ",".join(cyclic),
            f"groups {cyclic} form a cycle of inter-group edges: L_f cannot be made "
            "block lower triangular")
    return tuple(order), AssumptionResult(
        Assumption.NO_GROUP_CYCLE, True, ",".join(order),
        f"no cycle among groups; L_f is block lower triangular in group order {order}")


def _assumption3(topology: Topology, L_f: FloatArray,
                 groups: tuple[NDArray[np.intp], ...]) -> list[AssumptionResult]:
    names = topology.group_names
    results = []
    scale = max(1.0, float(np.max(np.abs(L_f))))
    for i, (gi, ix) in enumerate(zip(names, groups)):
        for j, (gj, jx) in enumerate(zip(names, groups)):
            block = L_f[np.ix_(ix, jx)]
            if i == j or not np.any(block):
                continue
            sums = block.sum(axis=1)
            bad = [(topology.groups[i][r], float(sums[r])) for r in range(ix.size)
                   if abs(sums[r]) > _ROW_SUM_TOL * scale]
            for agent, total in bad:
                results.append(AssumptionResult(
                    Assumption.ZERO_ROW_SUMS, False, agent,
                    f"agent '{agent}' (group '{gi}'): its row of L_{gi},{gj} sums to "
                    f"{total:.6g} (must be 0: weights from group '{gj}' must cancel)", total))
            if not bad:
                results.append(AssumptionResult(
                    Assumption.ZERO_ROW_SUMS, True, f"{gj}->{gi}",
                    f"every row of L_{gi},{gj} sums to 0"))
    if not results:
        results.append(AssumptionResult(Assumption.ZERO_ROW_SUMS, True, "",
                                        "no inter-group edges"))
    return results
