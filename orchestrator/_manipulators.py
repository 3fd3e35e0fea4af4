"""Manipulators: what stands between the swarm and the base station."""

from __future__ import annotations

import numpy as np

from ._execution import Execution

__all__ = ["PositionNoise"]


class PositionNoise:
    """Adds N(0, std^2) noise per axis to the measured positions, from ``rng`` only."""

    def __init__(self, *, std: float, rng: np.random.Generator) -> None:
        if not std > 0:
            raise ValueError(f"'std' must be > 0 (got {std})")
        self.std, self.rng = std, rng
        self._measured: np.ndarray | None = None

    def on_measure(self, ex: Execution, k: int) -> None:
        if self._measured is None or self._measured.shape != ex.Y.shape:
            self._measured = np.empty_like(ex.Y)
            ex.Y_MEASURED = self._measured
        np.add(ex.Y, self.rng.normal(0.0, self.std, size=ex.Y.shape), out=self._measured)
