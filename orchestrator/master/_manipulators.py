"""Manipulators: what stands between the swarm and the base station."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._execution import Measurement

__all__ = ["FixHold", "PositionNoise", "PositionDelay", "PositionOutliers"]


class PositionNoise:
    """Adds N(0, std²) noise per axis to the measured positions, drawn from ``rng`` only.

    Args:
        std: standard deviation per axis [m], > 0.
        rng: the seeded generator (the scenario's seed).
    """

    def __init__(self, *, std: float, rng: np.random.Generator) -> None:
        if not std > 0:
            raise ValueError(f"'std' must be > 0 (got {std})")
        self.std, self.rng = std, rng
        self._out: NDArray[np.float64] | None = None

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if self._out is None:
            self._out = np.empty_like(point.true)
        np.add(point.measured, self.rng.normal(0.0, self.std, size=point.true.shape), out=self._out)
        return self._out


class PositionDelay:
    """The base station receives the measurement of ``steps`` communication points ago.

    Before the first delayed measurement exists (k < steps) it receives the first one.

    Args:
        steps: the delay in communication steps, >= 1.
    """

    def __init__(self, *, steps: int) -> None:
        if steps < 1:
            raise ValueError(f"'steps' must be >= 1 (got {steps})")
        self.steps = steps
        self._ring = np.zeros((0, 0, 3))
        self._out = np.zeros((0, 3))

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        k = point.k
        if not self._ring.size:
            self._ring = np.repeat(point.measured[None], self.steps + 1, axis=0)
            self._out = np.empty_like(point.true)
        self._ring[k % (self.steps + 1)] = point.measured
        self._out[:] = (self._ring[(k - self.steps) % (self.steps + 1)] if k >= self.steps
                        else self._ring[0])
        return self._out


class PositionOutliers:
    """Loco Positioning outliers: at every fix point (k a multiple of ``every``) each
    agent's fix is, with ``probability``, displaced by ``distance`` in a direction uniform
    on the sphere; drawn from ``rng`` only (two draws per agent per fix point, outlier or
    not, so the stream does not depend on the outcome).

    Args:
        probability: P(outlier) per fix, in [0, 1).
        distance: displacement of an outlier [m], > 0.
        every: the fix period [communication steps], >= 1.
        rng: the seeded generator (the scenario's outlier stream).
    """

    def __init__(self, *, probability: float, distance: float, every: int,
                 rng: np.random.Generator) -> None:
        if not 0.0 <= probability < 1.0:
            raise ValueError(f"'probability' must be in [0, 1) (got {probability})")
        if not distance > 0:
            raise ValueError(f"'distance' must be > 0 (got {distance})")
        if every < 1:
            raise ValueError(f"'every' must be >= 1 (got {every})")
        self.probability, self.distance, self.every, self.rng = probability, distance, every, rng
        self.count = 0
        self._out = np.zeros((0, 3))

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if not self._out.size:
            self._out = np.empty_like(point.true)
        self._out[:] = point.measured
        if point.k % self.every == 0:
            m = point.true.shape[0]
            hit = self.rng.random(m) < self.probability
            direction = self.rng.normal(size=(m, 3))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            self._out[hit] += self.distance * direction[hit]
            self.count += int(hit.sum())
        return self._out


class FixHold:
    """Fixes every ``every`` communication steps: in between, the last fix is held (what
    the base station receives without an on-board estimator).

    Args:
        every: the fix period [communication steps], >= 2.
    """

    def __init__(self, *, every: int) -> None:
        if every < 2:
            raise ValueError(f"'every' must be >= 2 (got {every})")
        self.every = every
        self._out = np.zeros((0, 3))

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if not self._out.size:
            self._out = np.empty_like(point.true)
        if point.k % self.every == 0:
            self._out[:] = point.measured
        return self._out
