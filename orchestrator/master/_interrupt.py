"""SIGTERM handled like Ctrl-C, and no interrupt lost.

``timeout``, batch schedulers and Dask workers stop a process with SIGTERM, whose default
action kills it on the spot: no partial results, temp folders left behind.  Inside
:func:`terminate_as_interrupt` a SIGTERM raises :class:`Terminated` (a
``KeyboardInterrupt``) instead, so everything that handles Ctrl-C — the execution's
``interrupted`` status, saving the points recorded so far, removing temp folders — handles
it too.

A signal handler's exception is raised wherever the main thread happens to be when Python
runs the handler.  If that is a ``__del__``, a garbage-collector or weakref callback, a
generator being finalised or a ctypes callback, Python prints ``Exception ignored in …``
and carries on: the interrupt is lost and the run would complete as if nothing happened
(issue 19 item 9: ≈ 1 SIGTERM in 20 at the build → simulate boundary, where the FMU archives'
``ZipFile.__del__`` and ``importlib.metadata``'s generators run).  So the handlers also
record every signal in an :class:`InterruptLatch`; the run checks it at fixed points (before
the simulation, after every block the observers get, before the publish), where a swallowed
interrupt is raised again.
"""

from __future__ import annotations

import contextlib
import os
import select
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType

from ..results import HELD_SIGNALS, signals_held
from ._events import BlockEvent, RunStatus, StartEvent, StatusKind, StepEvent

__all__ = ["InterruptLatch", "SignalWatchdog", "Terminated", "interrupt_reason", "interrupted_status",
           "signal_watchdog", "terminate_as_interrupt"]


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


def interrupted_status(exc: KeyboardInterrupt, steps: int, t: float, note: str = "") -> RunStatus:
    """The ``interrupted`` status of a run that ``exc`` stopped with ``steps`` points saved,
    the last at ``t`` [s]: ``<what stopped it> at t = <t> s`` (then ``; <note>``)."""
    tail = f"; {note}" if note else ""
    return RunStatus(StatusKind.INTERRUPTED, f"{interrupt_reason(exc)} at t = {t:.6g} s{tail}", steps)


def _exception(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)


class InterruptLatch:
    """The SIGINT and SIGTERM a block received, kept even when the exception their handler
    raised was swallowed.

    A signal is *pending* from its arrival until something accounts for it: :meth:`check`
    (which raises it again), :meth:`settle` (the run's status took it in), or the
    exception reaching its handler, which then calls :meth:`settle`.
    """

    def __init__(self) -> None:
        self.received: list[int] = []  # signal numbers, in order of arrival
        self._accounted = 0
        self.handled = threading.Event()  # the Python handler ran at least once

    def handle(self, signum: int, _frame: FrameType | None) -> None:
        """The signal handler: record, then raise (``KeyboardInterrupt`` for SIGINT,
        :class:`Terminated` otherwise)."""
        self.received.append(signum)
        self.handled.set()
        raise _exception(signum)

    def pending(self) -> KeyboardInterrupt | None:
        """The first signal not yet accounted for, as the exception its handler raised."""
        if self._accounted < len(self.received):
            return _exception(self.received[self._accounted])
        return None

    def settle(self) -> None:
        """Every signal so far is accounted for (the run's status says it was interrupted)."""
        self._accounted = len(self.received)

    def check(self) -> None:
        """Raise a swallowed interrupt again (and account for it)."""
        exc = self.pending()
        if exc is not None:
            self.settle()
            raise exc

    def observer(self) -> LatchObserver:
        """An observer that raises a swallowed interrupt after each point or block it sees
        (put it last: every other observer has the point by then)."""
        return LatchObserver(self)


class LatchObserver:
    """:meth:`InterruptLatch.check` after every point and block (see :meth:`InterruptLatch.observer`)."""

    def __init__(self, latch: InterruptLatch) -> None:
        self.latch = latch

    def on_start(self, event: StartEvent) -> None:
        self.latch.check()

    def on_step(self, event: StepEvent) -> None:
        self.latch.check()

    def on_block(self, event: BlockEvent) -> None:
        self.latch.check()

    def on_end(self, status: RunStatus) -> None: ...


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[InterruptLatch]:
    """Within the block, SIGTERM raises :class:`Terminated` and SIGINT ``KeyboardInterrupt``
    (unless a program installed its own SIGINT handler; an enclosing block's is replaced, so
    the innermost block sees every signal), and both are recorded in the
    :class:`InterruptLatch` it yields; the previous handlers are restored afterwards.  Signal
    handlers belong to the main thread: elsewhere (e.g. a Dask worker thread) this installs
    nothing and the latch stays empty."""
    latch = InterruptLatch()
    if threading.current_thread() is not threading.main_thread():
        yield latch
        return
    previous_term = signal.signal(signal.SIGTERM, latch.handle)
    current = signal.getsignal(signal.SIGINT)  # Python's own, or an enclosing block's latch
    ours_int = (current is signal.default_int_handler
                or getattr(current, "__func__", None) is InterruptLatch.handle)
    previous_int = signal.signal(signal.SIGINT, latch.handle) if ours_int else None
    try:
        yield latch
    finally:
        with signals_held():  # both restored, whatever arrives meanwhile
            signal.signal(signal.SIGTERM, previous_term)
            if ours_int:
                signal.signal(signal.SIGINT, previous_int)


class SignalWatchdog:
    """Notices SIGINT and SIGTERM even while the main thread is stuck in native code.

    Python runs a signal's handler only when the main thread next executes Python: an
    in-process FMU call that never returns (a hang) would ignore Ctrl-C and SIGTERM for ever.
    While the watchdog runs, the C-level handler also writes the signal's number to a pipe
    (:func:`signal.set_wakeup_fd`), which a thread of the watchdog waits on; if it is not
    stopped ``grace`` seconds after the first such signal, the thread calls
    ``on_stuck(signal_number)`` (which is expected to save what it can and end the process).
    Use :func:`signal_watchdog` (it starts and stops it so that no interrupt can leave it
    running).
    """

    def __init__(self, on_stuck: Callable[[int], None], grace: float) -> None:
        if not grace > 0:
            raise ValueError(f"'grace' must be > 0 (got {grace})")
        self.on_stuck, self.grace = on_stuck, float(grace)
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Install the wakeup pipe and start the thread (main thread only)."""
        self._wake_r, self._wake_w = os.pipe()
        self._stop_r, self._stop_w = os.pipe()
        os.set_blocking(self._wake_w, False)  # the C handler must never block
        self._previous = signal.set_wakeup_fd(self._wake_w, warn_on_full_buffer=False)
        self._thread = threading.Thread(target=self._watch, name="niswarm-signal-watchdog",
                                        daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while True:
            ready, _, _ = select.select([self._wake_r, self._stop_r], [], [])
            if self._stop_r in ready:
                return
            stopping = [n for n in os.read(self._wake_r, 256) if n in HELD_SIGNALS]
            if not stopping:
                continue
            ready, _, _ = select.select([self._stop_r], [], [], self.grace)
            if not ready:
                self.on_stuck(stopping[0])
            return

    def stop(self) -> None:
        """Stop the thread (waiting for ``on_stuck`` if it already started), restore the
        previous wakeup fd (idempotent)."""
        if self._thread is None:
            return
        os.write(self._stop_w, b"x")
        self._thread.join()
        signal.set_wakeup_fd(self._previous)
        for fd in (self._wake_r, self._wake_w, self._stop_r, self._stop_w):
            os.close(fd)
        self._thread = None


@contextlib.contextmanager
def signal_watchdog(on_stuck: Callable[[int], None], grace: float) -> Iterator[bool]:
    """A :class:`SignalWatchdog` running within the block (yields whether it runs: only in
    the main thread, where signals are delivered).  Started and stopped with the signals
    held, and stopped in a ``finally`` entered before a held signal can be raised, so an
    interrupt at any moment never leaves it running."""
    watchdog = SignalWatchdog(on_stuck, grace)
    if threading.current_thread() is not threading.main_thread():
        yield False
        return
    try:
        with signals_held():
            watchdog.start()  # its thread inherits the held mask: signals go to the main thread
        yield True
    finally:
        with signals_held():
            watchdog.stop()
