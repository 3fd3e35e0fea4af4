"""Manipulators: what stands between the swarm and the base station."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ._execution import Measurement

__all__ = ["PositionNoise", "PositionDelay"]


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
