"""SIGTERM handled like Ctrl-C.

``timeout``, batch schedulers and Dask workers stop a process with SIGTERM, whose default
action kills it on the spot: no partial results, temp folders left behind.  Inside
:func:`terminate_as_interrupt` a SIGTERM raises :class:`Terminated` (a
``KeyboardInterrupt``) instead, so everything that handles Ctrl-C — the execution's
``interrupted`` status, saving the points recorded so far, removing temp folders — handles
it too.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

__all__ = ["Terminated", "interrupt_reason", "terminate_as_interrupt"]


class Terminated(KeyboardInterrupt):
    """A termination signal arrived (``signal_number``: which one)."""

    def __init__(self, signal_number: int) -> None:
        self.signal_number = signal_number
        super().__init__(signal.Signals(signal_number).name)


def interrupt_reason(exc: KeyboardInterrupt) -> str:
    """What stopped the run: ``by the user`` (Ctrl-C) or the signal name (``SIGTERM``)."""
    if isinstance(exc, Terminated):
        return signal.Signals(exc.signal_number).name
    return "by the user"


def _raise_terminated(signum: int, _frame: FrameType | None) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated`; the previous handler is restored
    afterwards.  Signal handlers belong to the main thread: elsewhere (e.g. a Dask worker
    thread) this does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
