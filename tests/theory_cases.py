"""The paper's two experiments built by hand from issue 2's text (no scenario files).

Exp 1: cf1..cf4 in one group, ring cf1-cf2-cf3-cf4-cf1 (weights 1), T1 pinned to cf1
and cf3 (g = 1).  Exp 2: group A = {cf1, cf2, cf3} and B = {cf4, cf5, cf6}, triangles
(weights 1); T1 -> cf1, T2 -> cf1, T3 -> cf4, T3 -> cf5 (g = 1); cf6 listens to cf1
with +1 and to cf2 with -1.  N(s) = -(s+1)/(s+10), sigma = 20, 40 s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from niswarm.models import DirectedEdge, Pin, Topology, TransferFunction, UndirectedEdge

N_PAPER = TransferFunction((-1.0, -1.0), (1.0, 10.0))
SIGMA = 20.0
DURATION = 40.0
T_MOVE = 25.0


def ring_topology() -> Topology:
    agents = ("cf1", "cf2", "cf3", "cf4")
    ring = tuple(UndirectedEdge(a, b, 1.0) for a, b in
                 (("cf1", "cf2"), ("cf2", "cf3"), ("cf3", "cf4"), ("cf4", "cf1")))
    return Topology(agents=agents, groups=(agents,), group_names=("G",), targets=("T1",),
                    undirected=ring, directed=(),
                    pins=(Pin("T1", "cf1", 1.0), Pin("T1", "cf3", 1.0)))


def two_group_topology(*, directed: tuple[DirectedEdge, ...] | None = None) -> Topology:
    agents = tuple(f"cf{i}" for i in range(1, 7))
    tri = tuple(UndirectedEdge(a, b, 1.0) for a, b in
                (("cf1", "cf2"), ("cf2", "cf3"), ("cf3", "cf1"),
                 ("cf4", "cf5"), ("cf5", "cf6"), ("cf6", "cf4")))
    links = directed if directed is not None else (
        DirectedEdge("cf1", "cf6", 1.0), DirectedEdge("cf2", "cf6", -1.0))
    return Topology(agents=agents, groups=(agents[:3], agents[3:]), group_names=("A", "B"),
                    targets=("T1", "T2", "T3"), undirected=tri, directed=links,
                    pins=(Pin("T1", "cf1", 1.0), Pin("T2", "cf1", 1.0),
                          Pin("T3", "cf4", 1.0), Pin("T3", "cf5", 1.0)))


def circle(n: int, spacing: float) -> Callable[[float], np.ndarray]:
    """h_i(t) = (cos(0.02 t + (i-1) spacing), sin(...), 0), shape (n, 3)."""
    offsets = np.arange(n) * spacing

    def h(t: float) -> np.ndarray:
        ph = 0.02 * t + offsets
        return np.stack([np.cos(ph), np.sin(ph), np.zeros(n)], axis=1)

    return h


def exp1_targets(t: float) -> np.ndarray:
    return np.array([[0.1 * max(t - T_MOVE, 0.0), 0.0, 1.0]])


def exp2_targets(t: float) -> np.ndarray:
    d = 0.1 * max(t - T_MOVE, 0.0)
    return np.array([[-2.5, 0.0, 1.0], [-0.5 + d, 1.0, 1.0], [1.5, -0.5 + d, 1.0]])


@dataclass(frozen=True)
class Experiment:
    topology: Topology
    p0: np.ndarray
    formation: Callable[[float], np.ndarray]
    targets: Callable[[float], np.ndarray]


def exp1() -> Experiment:
    p0 = np.array([(0.6, -0.3, 0.5), (0.4, 0.7, 0.6), (-0.8, 0.3, 0.4), (-0.2, -0.9, 0.5)])
    return Experiment(ring_topology(), p0, circle(4, np.pi / 2), exp1_targets)


def exp2() -> Experiment:
    p0 = np.array([(-0.8, 0.2, 0.5), (-1.6, 1.0, 0.6), (-2.2, 0.1, 0.4),
                   (2.0, -0.2, 0.5), (1.2, 0.8, 0.6), (0.7, -1.0, 0.4)])
    return Experiment(two_group_topology(), p0, circle(6, 2 * np.pi / 3), exp2_targets)
