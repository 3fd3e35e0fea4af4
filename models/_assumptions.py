"""The paper's Assumptions 1-3 (Section III) on a :class:`Topology`.

* Assumption 1, per group: undirected and connected inside, at least one pinned agent,
  hence ``L_ii > 0``;
* Assumption 2: no cycle among groups, hence ``L_f`` block lower triangular under a
  topological order of the groups (returned);
* Assumption 3: every off-diagonal block ``L_ij`` has zero row sums (failures name the
  agent whose row does not).
"""

from __future__ import annotations

import collections
import enum
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

from ._graph import Topology, group_indices, laplacians
from ._spectrum import group_eigenvalues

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
    """All results; ``group_order`` is a topological order of groups (None if cyclic);
    ``group_eigenvalues``: per group (``Topology.group_names`` order) the eigenvalues of
    its ``L_ii``, ascending (``numpy.linalg.eigvalsh`` up to 2048 agents in the group, above
    it the banded solver, equal to 1e-12 of the largest: :mod:`niswarm.models._spectrum`;
    Assumption 1's smallest one, and the certificate's modes, computed once)."""

    results: tuple[AssumptionResult, ...]
    group_order: tuple[str, ...] | None
    group_eigenvalues: tuple[FloatArray, ...] = ()

    @property
    def ok(self) -> bool:
        return all(r.ok for r in self.results)

    def of(self, assumption: Assumption) -> tuple[AssumptionResult, ...]:
        return tuple(r for r in self.results if r.assumption is assumption)


def check_assumptions(topology: Topology) -> AssumptionReport:
    """Check Assumption 1 per group, Assumption 2 and Assumption 3 per coupled row.

    Sparse throughout: the cost is linear in the edges and in the groups; a group's
    eigenvalues are dense (cubic in its size) up to 2048 agents, banded above (``O(n^2 b)``
    for a band of half-width ``b`` after reverse Cuthill–McKee; a ring: ``b = 2``)."""
    L_f = laplacians(topology).L_f
    scale = max(1.0, float(np.max(np.abs(L_f.data), initial=0.0)))
    groups = group_indices(topology)
    members = _group_edges(topology)
    pinned = _pinned_agents(topology)
    eigenvalues = tuple(group_eigenvalues(L_f[ix][:, ix]) for ix in groups)
    results = [_assumption1(name, topology.groups[k], ix, members[k], pinned[k], eigenvalues[k], scale)
               for k, (name, ix) in enumerate(zip(topology.group_names, groups))]
    order, result2 = _assumption2(topology)
    results.append(result2)
    results += _assumption3(topology, L_f, groups, scale)
    return AssumptionReport(tuple(results), order, eigenvalues)


def _group_edges(topology: Topology) -> list[tuple[list[int], list[int]]]:
    """Per group, the (row, column) local indices of its undirected edges, in edge order."""
    where = {a: (k, i) for k, g in enumerate(topology.groups) for i, a in enumerate(g)}
    out: list[tuple[list[int], list[int]]] = [([], []) for _ in topology.groups]
    for e in topology.undirected:  # both ends in one group (Topology checks it)
        (k, i), (_, j) = where[e.a], where[e.b]
        out[k][0].append(i)
        out[k][1].append(j)
    return out


def _pinned_agents(topology: Topology) -> list[list[str]]:
    """Per group, its pinned agents, sorted (each once)."""
    group_of = {a: k for k, g in enumerate(topology.groups) for a in g}
    out: list[set[str]] = [set() for _ in topology.groups]
    for p in topology.pins:
        out[group_of[p.agent]].add(p.agent)
    return [sorted(s) for s in out]


def _assumption1(name: str, group: tuple[str, ...], ix: NDArray[np.intp],
                 edges: tuple[list[int], list[int]], pinned: list[str],
                 eigenvalues: FloatArray, scale: float) -> AssumptionResult:
    rows, cols = edges
    adj = sp.coo_array((np.ones(len(rows)), (rows, cols)), shape=(len(ix), len(ix)))
    n_comp, labels = connected_components(adj, directed=False)
    lam_min = float(eigenvalues[0])
    problems = []
    if n_comp > 1:
        parts = [[a for k, a in enumerate(group) if labels[k] == c] for c in range(n_comp)]
        problems.append(f"not connected inside ({n_comp} parts: {parts})")
    if not pinned:
        problems.append("no agent is pinned to a target")
    if lam_min <= 1e-12 * scale:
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
    rank = {n: k for k, n in enumerate(names)}
    order: list[str] = []
    ready = collections.deque(n for n in names if indeg[n] == 0)
    while ready:
        n = ready.popleft()
        order.append(n)
        for s in sorted(succ[n], key=rank.__getitem__):
            indeg[s] -= 1
            if indeg[s] == 0:
                ready.append(s)
    if len(order) < len(names):
        placed = set(order)
        cyclic = [n for n in names if n not in placed]
        return None, AssumptionResult(
            Assumption.NO_GROUP_CYCLE, False, ",".join(cyclic),
            f"groups {cyclic} form a cycle of inter-group edges: L_f cannot be made "
            "block lower triangular")
    return tuple(order), AssumptionResult(
        Assumption.NO_GROUP_CYCLE, True, ",".join(order),
        f"no cycle among groups; L_f is block lower triangular in group order {order}")


def _assumption3(topology: Topology, L_f: sp.csr_array, groups: tuple[NDArray[np.intp], ...],
                 scale: float) -> list[AssumptionResult]:
    names = topology.group_names
    m = L_f.shape[0]
    group_of = np.empty(m, dtype=np.intp)
    position = np.empty(m, dtype=np.intp)  # an agent's place in its group
    for k, ix in enumerate(groups):
        group_of[ix] = k
        position[ix] = np.arange(ix.size)
    coo = L_f.tocoo()
    off = (group_of[coo.row] != group_of[coo.col]) & (coo.data != 0)
    rows, cols = coo.row[off], coo.col[off]
    # the coupled (i, j) group pairs, in the order the dense double loop met them
    pairs = sorted({(int(group_of[r]), int(group_of[c])) for r, c in zip(rows, cols)})
    results = []
    for i, j in pairs:
        ix, jx = groups[i], groups[j]
        gi, gj = names[i], names[j]
        coupled = np.unique(position[rows[(group_of[rows] == i) & (group_of[cols] == j)]])
        # each coupled row of L_ij summed densely, as the whole block was (same bits)
        sums = L_f[ix[coupled]][:, jx].toarray().sum(axis=1)
        bad = [(topology.groups[i][r], float(total)) for r, total in zip(coupled.tolist(), sums)
               if abs(total) > _ROW_SUM_TOL * scale]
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
