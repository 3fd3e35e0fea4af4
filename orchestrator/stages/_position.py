"""Measurement stages on the position: sensor noise, outliers, fix hold, latency.

:class:`PositionNoise` and :class:`PositionDelay` also run inside the C step loop
(:meth:`native`, kernels ``c/stage_noise.c`` and ``c/stage_delay.c``), sharing their state
with :meth:`measure`: the noise of point k is drawn once, in point order, whichever path
asks for it first (a (K, m, 3) draw is K (m, 3) draws of the same Generator), and the
delay's ring buffer is one array both paths write.
"""

from __future__ import annotations

import ctypes

import numpy as np
from numpy.typing import NDArray

from ..master import Measurement, NativeContext, NativeKernel, Signal

__all__ = ["FixHold", "PositionNoise", "PositionDelay", "PositionOutliers"]


class _NoiseState(ctypes.Structure):  # nsw_noise_state in c/stage_noise.c
    _fields_ = [("rows", ctypes.c_void_p)]


class _DelayState(ctypes.Structure):  # nsw_delay_state in c/stage_delay.c
    _fields_ = [("steps", ctypes.c_long), ("ring", ctypes.c_void_p)]


class PositionNoise:
    """Adds N(0, std²) noise per axis to the measured positions, drawn from ``rng`` only.

    Args:
        std: standard deviation per axis [m], > 0.
        rng: the seeded generator (the scenario's seed).
    """

    signal = Signal.MEASURED

    def __init__(self, *, std: float, rng: np.random.Generator) -> None:
        if not std > 0:
            raise ValueError(f"'std' must be > 0 (got {std})")
        self.std, self.rng = std, rng
        self._out: NDArray[np.float64] | None = None
        self._drawn = np.zeros((0, 0, 3))  # the noise of points _first .. _first + len - 1
        self._first = 0

    def draws(self, k0: int, count: int, m: int) -> NDArray[np.float64]:
        """(count, m, 3) C-contiguous: the noise [m] of points ``k0 .. k0 + count - 1``.

        Each point's (m, 3) block is drawn from ``rng`` once, in point order (points
        skipped are drawn and dropped); points before ``k0`` are forgotten.

        Raises:
            ValueError: ``k0`` is before a point already forgotten, or ``m`` changed.
        """
        if k0 < self._first or (len(self._drawn) and self._drawn.shape[1] != m):
            raise ValueError(f"noise of point {k0} for {m} agents is no longer available")
        have = self._first + len(self._drawn)
        if k0 + count > have:
            more = self.rng.normal(0.0, self.std, size=(k0 + count - have, m, 3))
            self._drawn = np.concatenate([self._drawn[k0 - self._first:], more[max(0, k0 - have):]]) \
                if k0 < have else more[k0 - have:]
        else:
            self._drawn = self._drawn[k0 - self._first:]
        self._first = k0
        return self._drawn[:count]

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if self._out is None:
            self._out = np.empty_like(point.true)
        np.add(point.measured, self.draws(point.k, 1, point.true.shape[0])[0], out=self._out)
        return self._out

    def native(self, context: NativeContext) -> NativeKernel | None:
        """This noise as a C kernel (None for a subclass, whose ``measure`` may differ)."""
        m = context.m
        fn = context.kernel("nsw_stage_noise")
        if type(self) is not PositionNoise or fn is None:
            return None
        state = _NoiseState()

        def prepare(k0: int, count: int) -> None:
            rows = self.draws(k0, count, m)  # C-contiguous, alive until the next draws()
            state.rows = rows.ctypes.data

        return NativeKernel(fn, ctypes.addressof(state), prepare=prepare, keep=(state,))


class PositionDelay:
    """The base station receives the measurement of ``steps`` communication points ago.

    Before the first delayed measurement exists (k < steps) it receives the first one.

    Args:
        steps: the delay in communication steps, >= 1.
    """

    signal = Signal.MEASURED

    def __init__(self, *, steps: int) -> None:
        if steps < 1:
            raise ValueError(f"'steps' must be >= 1 (got {steps})")
        self.steps = steps
        self._ring = np.zeros((0, 0, 3))
        self._out = np.zeros((0, 3))

    def ring(self, m: int) -> NDArray[np.float64]:
        """The (steps + 1, m, 3) ring buffer [m]: slot k mod (steps + 1) holds point k's input
        (zeros until written; points start at k = 0, whose input slot 0 then holds)."""
        if not self._ring.size:
            self._ring = np.zeros((self.steps + 1, m, 3))
            self._out = np.zeros((m, 3))
        return self._ring

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        k = point.k
        ring = self.ring(point.true.shape[0])  # k < steps reads slot 0: point 0's input
        ring[k % (self.steps + 1)] = point.measured
        self._out[:] = ring[(k - self.steps) % (self.steps + 1)] if k >= self.steps else ring[0]
        return self._out

    def native(self, context: NativeContext) -> NativeKernel | None:
        """This delay as a C kernel (None for a subclass)."""
        fn = context.kernel("nsw_stage_delay")
        if type(self) is not PositionDelay or fn is None:
            return None
        ring = self.ring(context.m)
        state = _DelayState(self.steps, ring.ctypes.data)
        return NativeKernel(fn, ctypes.addressof(state), keep=(state, ring))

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

    signal = Signal.MEASURED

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

    signal = Signal.MEASURED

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
