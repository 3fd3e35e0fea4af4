"""Manipulators: what stands between the swarm and the base station."""

from __future__ import annotations

import numpy as np

from ._execution import Execution

__all__ = ["PositionNoise", "PositionDelay"]


class PositionNoise:
    """Adds N(0, std^2) noise per axis to the measured positions, from ``rng`` only."""

    def __init__(self, *, std: float, rng: np.random.Generator) -> None:
        if not std > 0:
            raise ValueError(f"'std' must be > 0 (got {std})")
        self.std, self.rng = std, rng
        self._measured: np.ndarray | None = None

    def on_measure(self, ex: Execution, k: int) -> None:
        if self._measured is None:
            self._measured = np.empty_like(ex.Y)
        np.add(ex.Y_MEASURED, self.rng.normal(0.0, self.std, size=ex.Y.shape), out=self._measured)
        ex.Y_MEASURED = self._measured


class PositionDelay:
    """The master sees the measurement of ``steps`` communication points ago.

    Before the first delayed measurement exists (k < steps) it sees the first one.
    """

    def __init__(self, *, steps: int) -> None:
        if steps < 1:
            raise ValueError(f"'steps' must be >= 1 (got {steps})")
        self.steps = steps
        self._ring: np.ndarray | None = None

    def on_measure(self, ex: Execution, k: int) -> None:
        if self._ring is None:
            self._ring = np.repeat(ex.Y_MEASURED[None], self.steps + 1, axis=0)
            self._out = np.empty_like(ex.Y)
        self._ring[k % (self.steps + 1)] = ex.Y_MEASURED
        self._out[:] = self._ring[(k - self.steps) % (self.steps + 1)] if k >= self.steps \
            else self._ring[0]
        ex.Y_MEASURED = self._out
