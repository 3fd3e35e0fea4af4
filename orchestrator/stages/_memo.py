"""Per-point inputs of a stage computed once each, in point order, whichever path asks first.

A stage whose C kernel reads per-point inputs drawn at random (outlier displacements, wind
samples) makes them in ``prepare(k0, count)`` for a whole C call, and its Python method asks
for one point at a time (the reference path, or a point the C loop hands back).  Both must
see the same numbers, so the inputs of point k are made once, by the same Generator calls in
the same order as the Python method alone would make them, and kept until a later call no
longer needs them (:class:`PointMemo`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

__all__ = ["PointMemo"]


class PointMemo:
    """Rows of per-point arrays, made in point order and served to any caller.

    Args:
        make: ``make(k, n)`` -> the arrays of points ``k .. k + n - 1``, each of shape
            (n, ...); called with consecutive ranges only (the first from point 0).
    """

    def __init__(self, make: Callable[[int, int], tuple[NDArray, ...]]) -> None:
        self._make = make
        self._rows: tuple[NDArray, ...] | None = None  # points _first .. _first + len - 1
        self._first = 0
        self._made = 0  # points made so far (0 .. _made - 1)

    def rows(self, k0: int, count: int) -> tuple[NDArray, ...]:
        """The arrays of points ``k0 .. k0 + count - 1``, each C-contiguous (count, ...),
        alive until the next call; points before ``k0`` are forgotten and points skipped
        are made (in order) and dropped.

        Raises:
            ValueError: ``k0`` is before a point already forgotten.
        """
        if k0 < self._first:
            raise ValueError(f"the inputs of point {k0} are no longer available (first kept: {self._first})")
        end = k0 + count
        if end > self._made:
            more = self._make(self._made, end - self._made)
            if self._rows is None or k0 >= self._made:
                self._rows = tuple(a[k0 - self._made:] for a in more)
            else:
                self._rows = tuple(np.concatenate([old[k0 - self._first:], new])
                                   for old, new in zip(self._rows, more))
            self._made = end
        else:
            self._rows = tuple(a[k0 - self._first:] for a in self._rows)
        self._first = k0
        return tuple(np.ascontiguousarray(a[:count]) for a in self._rows)
