"""One memory arena for an execution's FMU instances (``c/niswarm_arena.c``).

Part of the FMU adapter.  niswarm's own FMUs allocate their whole instance in one block
through the FMI 2 ``allocateMemory`` callback and free it through ``freeMemory``; an
:class:`InstanceArena` gives them callbacks that, while :meth:`InstanceArena.window` is
open around one ``fmi2Instantiate``, place that block right after the previous one in
2 MiB-aligned chunks with ``madvise(MADV_HUGEPAGE)`` (Linux transparent huge pages in
``madvise`` or ``always`` mode): the instances lie in stepping order, contiguous, with no
allocator headers or Python objects between them, spanning a few TLB entries instead of
one per 4 KiB page.  Outside the window (FMU-state snapshots) the callbacks are calloc and
free.  The arena's memory is unmapped when :meth:`release` has been called and its last
block is freed (the instances outlive the Python object safely).  Third-party FMUs never
get these callbacks (``FmuChoice.arena`` is set only for niswarm's own): one that frees or
reallocates callback memory with libc would break.  Results do not depend on where an
instance lives.
"""

from __future__ import annotations

import contextlib
import ctypes
from collections.abc import Iterator
from pathlib import Path

__all__ = ["InstanceArena", "huge_pages_available"]

_CHUNK = 8 << 20  # bytes per chunk: a 4096-agent swarm's instances in two
_THP = Path("/sys/kernel/mm/transparent_hugepage/enabled")


def huge_pages_available(path: Path = _THP) -> bool:
    """Whether transparent huge pages honour ``madvise`` (mode ``always`` or ``madvise``)."""
    try:
        text = path.read_text()
    except OSError:
        return False
    return "[always]" in text or "[madvise]" in text


def _declare(lib: ctypes.CDLL) -> None:
    lib.niswarm_arena_new.restype = ctypes.c_void_p
    lib.niswarm_arena_new.argtypes = [ctypes.c_size_t, ctypes.c_int]
    lib.niswarm_arena_release.restype = None
    lib.niswarm_arena_release.argtypes = [ctypes.c_void_p]
    lib.niswarm_arena_begin.restype = None
    lib.niswarm_arena_begin.argtypes = [ctypes.c_void_p]
    lib.niswarm_arena_end.restype = None
    lib.niswarm_arena_end.argtypes = []
    lib.niswarm_arena_huge.restype = ctypes.c_int
    lib.niswarm_arena_huge.argtypes = [ctypes.c_void_p]
    lib.niswarm_arena_bytes.restype = ctypes.c_size_t
    lib.niswarm_arena_bytes.argtypes = [ctypes.c_void_p]


class InstanceArena:
    """An arena in the compiled batch library ``lib`` (a :class:`ctypes.CDLL` holding
    ``c/niswarm_arena.c``).  Use :meth:`create`, which returns None without one.

    Args:
        lib: the loaded library (never unloaded: the callbacks stay valid).
        huge: ask for huge pages.
    """

    def __init__(self, lib: ctypes.CDLL, *, huge: bool) -> None:
        _declare(lib)
        self._lib = lib
        self._arena: int | None = lib.niswarm_arena_new(_CHUNK, 1 if huge else 0) or None
        if self._arena is None:
            raise MemoryError("cannot create an instance arena")
        self.allocate_address = ctypes.cast(lib.niswarm_arena_calloc, ctypes.c_void_p).value or 0
        self.free_address = ctypes.cast(lib.niswarm_arena_free, ctypes.c_void_p).value or 0

    @classmethod
    def create(cls, lib: ctypes.CDLL | None) -> InstanceArena | None:
        """An arena (huge pages where the kernel offers them), or None when ``lib`` is None
        (no compiled batch library: the instances use calloc)."""
        if lib is None:
            return None
        return cls(lib, huge=huge_pages_available())

    @property
    def open(self) -> bool:
        """Whether blocks can still be placed (not released)."""
        return self._arena is not None

    @property
    def huge_pages(self) -> bool:
        """Whether the kernel took the huge-page advice for every chunk so far."""
        return bool(self._arena and self._lib.niswarm_arena_huge(self._arena))

    @property
    def bytes(self) -> int:
        """Bytes placed so far."""
        return int(self._lib.niswarm_arena_bytes(self._arena)) if self._arena else 0

    @contextlib.contextmanager
    def window(self) -> Iterator[None]:
        """This thread's FMU allocations come from the arena inside the ``with`` block."""
        if self._arena is None:
            raise RuntimeError("the instance arena was released")
        self._lib.niswarm_arena_begin(self._arena)
        try:
            yield
        finally:
            self._lib.niswarm_arena_end()

    def release(self) -> None:
        """The owner lets go (idempotent): no block is placed any more; the memory goes with
        the last instance freed."""
        arena, self._arena = self._arena, None
        if arena is not None:
            self._lib.niswarm_arena_release(arena)
