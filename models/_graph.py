"""Graph algebra of the group formation scheme: topology records and Laplacians.

Agents are indexed in ``Topology.agents`` order, targets in ``Topology.targets`` order.
The tracking signal of the paper's control law (3) is

    xi = L_f (y - h) + L_tau r,

with ``L_f = D - A`` over every agent-agent edge (``A[i, j]`` = weight of the edge on
which agent ``i`` listens to agent ``j``) plus the pinning gains on the diagonal, and
``L_tau[i, k] = -g`` for a pin of gain ``g`` from target ``k`` to agent ``i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = [
    "DirectedEdge",
    "Laplacians",
    "Pin",
    "Topology",
    "TopologyError",
    "UndirectedEdge",
    "diagonal_blocks",
    "group_indices",
    "laplacians",
    "remaining_topology",
]

FloatArray = NDArray[np.float64]


class TopologyError(ValueError):
    """The topology is structurally invalid (unknown names, overlapping groups, ...)."""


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
        known = set(self.agents)
        for name, members in zip(self.group_names, self.groups):
            if not members:
                raise TopologyError(f"group '{name}' has no agents")
            for agent in members:
                if agent not in known:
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
    L_f = laplacians(topology).L_f  # sparse: a dense m x m L_f is 2 GiB at 16,384 agents
    return tuple(L_f[ix][:, ix].toarray() for ix in group_indices(topology))


def remaining_topology(topology: Topology, removed: set[str]) -> Topology | None:
    """``topology`` without the ``removed`` agents and every edge, link and pin that
    touches them; a group left empty is dropped.  None when no agent remains."""
    keep = tuple(a for a in topology.agents if a not in removed)
    if not keep:
        return None
    groups = [(name, tuple(a for a in members if a not in removed))
              for name, members in zip(topology.group_names, topology.groups)]
    groups = [(name, members) for name, members in groups if members]
    return Topology(
        agents=keep, groups=tuple(m for _, m in groups), group_names=tuple(n for n, _ in groups),
        targets=topology.targets,
        undirected=tuple(UndirectedEdge(e.a, e.b, e.weight) for e in topology.undirected
                         if e.a not in removed and e.b not in removed),
        directed=tuple(DirectedEdge(e.source, e.sink, e.weight) for e in topology.directed
                       if e.source not in removed and e.sink not in removed),
        pins=tuple(Pin(p.target, p.agent, p.gain) for p in topology.pins if p.agent not in removed))
