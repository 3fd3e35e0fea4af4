"""Random topologies for a sweep: connected groups with a random valid pinning.

A topology replaces the base scenario's ``agents``, ``groups``, ``targets`` and ``graph``:
``agents`` agents named ``a1 … aN`` split into ``groups`` groups (sizes differing by at
most one), each group with its own static target ``T<g>`` at ``(spacing * g, 0, 1)`` m, a
circle formation of ``radius`` (phases evenly spaced), and inside the group a random
connected graph — a random spanning tree plus every other pair with probability
``edge_probability``, weights 1 — with each agent pinned to its group's target with
probability ``pin_probability`` (gain 1; at least one per group).  Connected and pinned,
every L_ii is positive definite (Assumption 1); there are no links between groups.
Initial positions are uniform within ±1 m (x, y) and 0–0.5 m below the target.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["TopologyDraw", "random_topology"]


class TopologyDraw(BaseModel):
    """Parameters of the random topologies of a ``topology`` axis (see the module)."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)

    agents: int = Field(ge=1, le=10_000)
    groups: int = Field(1, ge=1)
    edge_probability: float = Field(0.3, ge=0, le=1)
    pin_probability: float = Field(0.25, ge=0, le=1)
    radius: float = Field(1.0, gt=0, description="formation circle radius [m]")
    spacing: float = Field(4.0, gt=0, description="distance between group targets [m]")
    count: int | None = Field(None, ge=1, le=100_000)

    @model_validator(mode="after")
    def _sizes(self) -> TopologyDraw:
        if self.groups > self.agents:
            raise ValueError(f"needs 'groups' <= 'agents' (got {self.groups} > {self.agents})")
        return self


def _group_graph(names: list[str], p: float, rng: np.random.Generator) -> list[dict[str, Any]]:
    order = [names[int(i)] for i in rng.permutation(len(names))]
    pairs = {frozenset((order[k], order[int(rng.integers(k))])) for k in range(1, len(order))}
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            pair = frozenset((names[i], names[j]))
            if pair not in pairs and rng.random() < p:
                pairs.add(pair)
    ordered = sorted(tuple(sorted(pair, key=names.index)) for pair in pairs)
    return [{"between": list(pair), "weight": 1.0} for pair in ordered]


def random_topology(draw: TopologyDraw, rng: np.random.Generator) -> dict[str, Any]:
    """One topology as scenario tables: ``{"agents", "groups", "targets", "graph"}``."""
    sizes = [draw.agents // draw.groups + (g < draw.agents % draw.groups)
             for g in range(draw.groups)]
    agents, groups, targets, edges, pins = [], [], [], [], []
    first = 0
    for g, size in enumerate(sizes):
        names = [f"a{first + k + 1}" for k in range(size)]
        first += size
        centre = (draw.spacing * g, 0.0, 1.0)
        target = f"T{g + 1}"
        targets.append({"name": target, "trajectory": {"kind": "static", "position": list(centre)}})
        groups.append({"name": f"G{g + 1}", "agents": names, "formation": {
            "kind": "circle", "radius": draw.radius, "angular_rate": 0.0,
            "phases": [2.0 * math.pi * k / size for k in range(size)]}})
        for name in names:
            offset = rng.uniform(-1.0, 1.0, 2)
            agents.append({"name": name, "position": [centre[0] + float(offset[0]),
                                                       centre[1] + float(offset[1]),
                                                       centre[2] - float(rng.uniform(0.0, 0.5))]})
        edges += _group_graph(names, draw.edge_probability, rng)
        pinned = [n for n in names if rng.random() < draw.pin_probability]
        if not pinned:
            pinned = [names[int(rng.integers(size))]]
        pins += [{"target": target, "agent": n, "gain": 1.0} for n in pinned]
    return {"agents": agents, "groups": groups, "targets": targets,
            "graph": {"edges": edges, "links": [], "pins": pins}}
