"""From a scenario to the objects of the theory core: topology and controller N(s).

Agents are ordered group by group, in the order the scenario's ``groups`` lists them;
every array of a run (``y``, ``xi``, ...) uses that order.
"""

from __future__ import annotations

import numpy as np

from niswarm.models import (
    DirectedEdge,
    Pin,
    StateSpace,
    Topology,
    TransferFunction,
    UndirectedEdge,
    realise,
)

from ._format import Agent, Scenario

__all__ = ["scenario_topology", "scenario_controller", "scenario_realisation", "ordered_agents"]


def ordered_agents(scenario: Scenario) -> tuple[Agent, ...]:
    """The scenario's agents, group by group (the order of every result array)."""
    by_name = {a.name: a for a in scenario.agents}
    return tuple(by_name[name] for g in scenario.groups for name in g.agents)


def scenario_topology(scenario: Scenario) -> Topology:
    """The communication graph of a (name-consistent) scenario."""
    graph = scenario.graph
    return Topology(
        agents=tuple(a.name for a in ordered_agents(scenario)),
        groups=tuple(tuple(g.agents) for g in scenario.groups),
        group_names=tuple(g.name for g in scenario.groups),
        targets=tuple(t.name for t in scenario.targets),
        undirected=tuple(UndirectedEdge(e.between[0], e.between[1], e.weight) for e in graph.edges),
        directed=tuple(DirectedEdge(link.source, link.sink, link.weight) for link in graph.links),
        pins=tuple(Pin(p.target, p.agent, p.gain) for p in graph.pins),
    )


def scenario_controller(scenario: Scenario) -> TransferFunction | StateSpace:
    """N(s) as written in the scenario (one axis)."""
    c = scenario.controller
    if c.transfer_function is not None:
        return TransferFunction(tuple(c.transfer_function.num), tuple(c.transfer_function.den))
    ss = c.state_space
    if ss is None:  # excluded by validation; kept for direct callers
        raise ValueError("controller needs 'transfer_function' or 'state_space'")
    return StateSpace(np.array(ss.A, dtype=float), np.array(ss.B, dtype=float),
                      np.array(ss.C, dtype=float), np.array(ss.D, dtype=float))


def scenario_realisation(scenario: Scenario) -> StateSpace:
    """A minimal state-space realisation of the scenario's N(s) (one axis)."""
    n = scenario_controller(scenario)
    return realise(n) if isinstance(n, TransferFunction) else n
