"""A memo of pure theory computations over the cases of one plan (a sweep's pass one).

The cases of a sweep repeat the same theory over and over: a σ × h grid has one graph, a
Monte Carlo over noise has one system.  :class:`TheoryMemo` is an explicit object — made by
the caller for one plan and passed down, never module state — that remembers the result
of a pure function for its exact arguments: every float by its 8 bytes (so ``-0.0`` is not
``0.0``, ``1`` is not ``1.0``), every array by its dtype, shape and bytes, every frozen
record by its type and fields.  A result served from it is therefore the object the call
would have computed for those inputs (the functions are deterministic), shared: callers
must not mutate it.  Arguments it cannot key exactly (an unknown type) are computed every
time, never guessed.
"""

from __future__ import annotations

import dataclasses
import enum
import struct
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

__all__ = ["TheoryMemo", "memo_call"]

_R = TypeVar("_R")
_PACK = struct.Struct("<d").pack


class _Unkeyable(TypeError):
    """An argument without an exact key."""


def _exact(value: Any) -> Any:
    """A hashable key equal for two values exactly when they are the same input."""
    if isinstance(value, enum.Enum):
        return ("enum", type(value).__module__, type(value).__qualname__, _exact(value.value))
    if value is None or isinstance(value, (bool, str, bytes)):
        return (type(value).__name__, value)
    if isinstance(value, TheoryMemo):  # passed down to the function: not an input of its result
        return ("memo",)
    if isinstance(value, int):
        return ("int", value)
    if isinstance(value, float):
        return ("float", _PACK(value))
    if isinstance(value, complex):
        return ("complex", _PACK(value.real), _PACK(value.imag))
    if isinstance(value, np.ndarray):
        if value.dtype.hasobject:
            raise _Unkeyable("object array")
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, np.generic):
        return _exact(np.asarray(value))
    if isinstance(value, (tuple, list)):
        return (type(value).__name__, tuple(_exact(v) for v in value))
    if isinstance(value, dict):
        return ("dict", tuple(sorted(((_exact(k), _exact(v)) for k, v in value.items()), key=repr)))
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return (type(value).__module__, type(value).__qualname__,
                tuple((f.name, _exact(getattr(value, f.name))) for f in dataclasses.fields(value)))
    raise _Unkeyable(f"no exact key for {type(value).__name__}")


class TheoryMemo:
    """Results of pure functions by their exact arguments, the last ``size`` of them.

    Args:
        size: entries kept (least recently used dropped first), so a sweep whose every case
            has its own graph keeps bounded memory.

    Attributes:
        hits, misses: calls served from the memo / computed.
    """

    def __init__(self, size: int = 256) -> None:
        if not (isinstance(size, int) and size >= 1):
            raise ValueError(f"'size' must be an integer >= 1 (got {size!r})")
        self._size = size
        self._entries: OrderedDict[Any, Any] = OrderedDict()
        self.hits = self.misses = 0

    def __call__(self, fn: Callable[..., _R], /, *args: Any, **kwargs: Any) -> _R:
        """``fn(*args, **kwargs)``, computed once per exact set of arguments."""
        try:
            key = (fn, _exact(args), _exact(kwargs))
        except _Unkeyable:
            self.misses += 1
            return fn(*args, **kwargs)
        if key in self._entries:
            self._entries.move_to_end(key)
            self.hits += 1
            return self._entries[key]  # type: ignore[no-any-return]
        self.misses += 1
        result = fn(*args, **kwargs)  # an exception is not remembered: the next call raises again
        self._entries[key] = result
        if len(self._entries) > self._size:
            self._entries.popitem(last=False)
        return result

    def __len__(self) -> int:
        return len(self._entries)


def memo_call(memo: TheoryMemo | None, fn: Callable[..., _R], /, *args: Any, **kwargs: Any) -> _R:
    """``memo(fn, ...)``, or ``fn(...)`` itself when ``memo`` is None."""
    return fn(*args, **kwargs) if memo is None else memo(fn, *args, **kwargs)
