"""Graph algebra of the group formation scheme: Laplacians, Assumptions 1-3, Lemma 3.

Agents are indexed in ``Topology.agents`` order, targets in ``Topology.targets`` order.
The tracking signal of the paper's control law (3) is

    xi = L_f (y - h) + L_tau r,

with ``L_f = D - A`` over every agent-agent edge (``A[i, j]`` = weight of the edge on
which agent ``i`` listens to agent ``j``) plus the pinning gains on the diagonal, and
``L_tau[i, k] = -g`` for a pin of gain ``g`` from target ``k`` to agent ``i``.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import connected_components

__all__ = [
    "Assumption",
    "AssumptionReport",
    "AssumptionResult",
    "DirectedEdge",
    "FormationCheck",
    "Laplacians",
    "Pin",
    "SingularLaplacianError",
    "Topology",
    "TopologyError",
    "UndirectedEdge",
    "check_assumptions",
    "check_formation_weights",
    "diagonal_blocks",
    "formation_weights",
    "group_indices",
    "laplacians",
]

FloatArray = NDArray[np.float64]
_ROW_SUM_TOL = 1e-12
_ETA_TOL = 1e-9


class TopologyError(ValueError):
    """The topology is structurally invalid (unknown names, overlapping groups, ...)."""


class SingularLaplacianError(ValueError):
    """``L_f`` is singular (some group has no pinned agent or is disconnected)."""


@dataclass(frozen=True, slots=True)
class UndirectedEdge:
    """Edge inside one group: ``a`` and ``b`` listen to each other with ``weight > 0``."""

    a: str
    b: str
    weight: float


@dataclass(frozen=True, slots=True)
class DirectedEdge:
    """Edge between groups: ``sink`` listens to ``source`` with a signed ``weight``."""

    source: str
    sink: str
    weight: float


@dataclass(frozen=True, slots=True)
class Pin:
    """Pinning edge: ``agent`` listens to ``target`` with ``gain > 0``."""

    target: str
    agent: str
    gain: float


@dataclass(frozen=True, slots=True)
class Topology:
    """Agents, their groups (the paper's V_i), targets and every edge.

    ``groups[i]`` lists the agents of group ``group_names[i]``; groups partition
    ``agents``.  Raises :class:`TopologyError` naming the first structural problem;
    the paper's Assumptions are checked separately by :func:`check_assumptions`.
    """

    agents: tuple[str, ...]
    groups: tuple[tuple[str, ...], ...]
    group_names: tuple[str, ...]
    targets: tuple[str, ...]
    undirected: tuple[UndirectedEdge, ...]
    directed: tuple[DirectedEdge, ...]
    pins: tuple[Pin, ...]

    def __post_init__(self) -> None:
        _unique("agents", self.agents)
        _unique("targets", self.targets)
        _unique("group_names", self.group_names)
        if len(self.groups) != len(self.group_names):
            raise TopologyError(f"'groups' has {len(self.groups)} entries but 'group_names' "
                                f"has {len(self.group_names)}")
        self._check_groups()
        group_of = self.group_of()
        self._check_undirected(group_of)
        self._check_directed(group_of)
        self._check_pins()

    def _check_groups(self) -> None:
        seen: dict[str, str] = {}
        for name, members in zip(self.group_names, self.groups):
            if not members:
                raise TopologyError(f"group '{name}' has no agents")
            for agent in members:
                if agent not in self.agents:
                    raise TopologyError(f"group '{name}': unknown agent '{agent}'")
                if agent in seen:
                    raise TopologyError(f"agent '{agent}' is in groups '{seen[agent]}' "
                                        f"and '{name}'")
                seen[agent] = name
        missing = [a for a in self.agents if a not in seen]
        if missing:
            raise TopologyError(f"agents {missing} belong to no group")

    def _check_undirected(self, group_of: dict[str, str]) -> None:
        pairs: set[frozenset[str]] = set()
        for k, e in enumerate(self.undirected):
            where = f"undirected[{k}] ({e.a}-{e.b})"
            _known_agents(where, (e.a, e.b), group_of)
            if e.a == e.b:
                raise TopologyError(f"{where}: self-loop")
            if group_of[e.a] != group_of[e.b]:
                raise TopologyError(f"{where}: joins groups '{group_of[e.a]}' and "
                                    f"'{group_of[e.b]}' (use a directed edge between groups)")
            if not (np.isfinite(e.weight) and e.weight > 0):
                raise TopologyError(f"{where}: 'weight' must be > 0 (got {e.weight})")
            pair = frozenset((e.a, e.b))
            if pair in pairs:
                raise TopologyError(f"{where}: duplicate edge")
            pairs.add(pair)

    def _check_directed(self, group_of: dict[str, str]) -> None:
        pairs: set[tuple[str, str]] = set()
        for k, e in enumerate(self.directed):
            where = f"directed[{k}] ({e.source}->{e.sink})"
            _known_agents(where, (e.source, e.sink), group_of)
            if group_of[e.source] == group_of[e.sink]:
                raise TopologyError(f"{where}: both agents are in group "
                                    f"'{group_of[e.sink]}' (use an undirected edge)")
            if not (np.isfinite(e.weight) and e.weight != 0):
                raise TopologyError(f"{where}: 'weight' must be finite and non-zero "
                                    f"(got {e.weight})")
            if (e.source, e.sink) in pairs:
                raise TopologyError(f"{where}: duplicate edge")
            pairs.add((e.source, e.sink))

    def _check_pins(self) -> None:
        pairs: set[tuple[str, str]] = set()
        for k, p in enumerate(self.pins):
            where = f"pins[{k}] ({p.target}->{p.agent})"
            if p.target not in self.targets:
                raise TopologyError(f"{where}: unknown target '{p.target}'")
            if p.agent not in self.agents:
                raise TopologyError(f"{where}: unknown agent '{p.agent}'")
            if not (np.isfinite(p.gain) and p.gain > 0):
                raise TopologyError(f"{where}: 'gain' must be > 0 (got {p.gain})")
            if (p.target, p.agent) in pairs:
                raise TopologyError(f"{where}: duplicate pin")
            pairs.add((p.target, p.agent))

    def group_of(self) -> dict[str, str]:
        """Map agent name -> group name."""
        return {a: name for name, members in zip(self.group_names, self.groups)
                for a in members}

    def agent_index(self) -> dict[str, int]:
        return {a: i for i, a in enumerate(self.agents)}

    def target_index(self) -> dict[str, int]:
        return {t: k for k, t in enumerate(self.targets)}


def _unique(name: str, items: Sequence[str]) -> None:
    seen: set[str] = set()
    for item in items:
        if item in seen:
            raise TopologyError(f"'{name}': duplicate name '{item}'")
        seen.add(item)


def _known_agents(where: str, names: Sequence[str], group_of: dict[str, str]) -> None:
    for n in names:
        if n not in group_of:
            raise TopologyError(f"{where}: unknown agent '{n}'")


@dataclass(frozen=True, slots=True, eq=False)
class Laplacians:
    """``L_f`` (m, m) and ``L_tau`` (m, tau) as CSR arrays; ``xi = L_f (y-h) + L_tau r``."""

    L_f: sp.csr_array
    L_tau: sp.csr_array


def laplacians(topology: Topology) -> Laplacians:
    """Build ``L_f = D - A + diag(pin gains)`` and ``L_tau`` (``-g`` per pin)."""
    idx = topology.agent_index()
    tidx = topology.target_index()
    m, tau = len(topology.agents), len(topology.targets)
    rows: list[int] = []
    cols: list[int] = []
    vals: list[float] = []
    for e in topology.undirected:
        i, j = idx[e.a], idx[e.b]
        rows += [i, j]
        cols += [j, i]
        vals += [e.weight, e.weight]
    for e in topology.directed:
        rows.append(idx[e.sink])
        cols.append(idx[e.source])
        vals.append(e.weight)
    A = sp.coo_array((vals, (rows, cols)), shape=(m, m)).tocsr()
    pin_sum = np.zeros(m)
    p_rows, p_cols, p_vals = [], [], []
    for p in topology.pins:
        pin_sum[idx[p.agent]] += p.gain
        p_rows.append(idx[p.agent])
        p_cols.append(tidx[p.target])
        p_vals.append(-p.gain)
    degree = np.asarray(A.sum(axis=1)).ravel()
    L_f = (sp.diags_array(degree + pin_sum) - A).tocsr()
    L_tau = sp.coo_array((p_vals, (p_rows, p_cols)), shape=(m, tau)).tocsr()
    return Laplacians(sp.csr_array(L_f), sp.csr_array(L_tau))


def group_indices(topology: Topology) -> tuple[NDArray[np.intp], ...]:
    """Agent indices of each group, in ``group_names`` order."""
    idx = topology.agent_index()
    return tuple(np.array([idx[a] for a in g], dtype=np.intp) for g in topology.groups)


def diagonal_blocks(topology: Topology) -> tuple[FloatArray, ...]:
    """Dense ``L_ii`` for each group (rows and columns in the group's agent order)."""
    L_f = laplacians(topology).L_f.toarray()
    return tuple(L_f[np.ix_(ix, ix)] for ix in group_indices(topology))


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
