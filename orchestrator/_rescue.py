"""A run's two ways out that bypass its main thread.

Within :func:`rescued` (the simulation), an in-process FMU that calls ``exit()`` (the exit
guard: the run ends ``failed``, exit code 1, never the FMU's code) and a main thread still
inside native code ``grace`` s after SIGINT or SIGTERM (the signal watchdog: ``interrupted``,
exit code 130) each publish the points saved so far and end the process (``os._exit``: its
main thread is not coming back).  Whichever comes first does; the other waits for it.
docs/orchestrator.md, "In-process FMUs: what is guaranteed".
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

from .master import FailureCause, RunStatus, StatusKind, Terminated, interrupted_status, signal_watchdog
from .master.native import exit_guard

__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "rescued"]

EXIT_INTERRUPTED = 130  # niswarm run's code for an interrupted run (128 + SIGINT)
EXIT_FAILED = 1


@contextlib.contextmanager
def rescued(saved: Callable[[], tuple[int, float]], publish: Callable[[RunStatus], None],
            grace: float) -> Iterator[None]:
    """Within the block, the exit guard and the signal watchdog are armed.

    Args:
        saved: (steps, time [s]) of the last point every observer has.
        publish: writes and publishes the run with a status (from the rescuing thread).
        grace: seconds the main thread may stay in native code after a signal.
    """
    claimed = threading.Lock()

    def on_exit() -> None:
        steps, t = saved()
        _rescue(claimed, publish, EXIT_FAILED, RunStatus(
            StatusKind.FAILED, f"an in-process FMU called exit() after t = {t:.6g} s (the last "
            "point saved); niswarm saved the run and exits 1 (process = \"out\" names the FMU)",
            steps, FailureCause.FMU))

    def on_stuck(signum: int) -> None:
        steps, t = saved()
        exc = KeyboardInterrupt() if signum == signal.SIGINT else Terminated(signum)
        _rescue(claimed, publish, EXIT_INTERRUPTED, interrupted_status(
            exc, steps, t, f"the main thread stayed in native code (an in-process FMU call) for "
            f"{grace:g} s after the signal, so niswarm saved the points so far and ended its process"))

    with exit_guard(on_exit), signal_watchdog(on_stuck, grace):
        yield


def _rescue(claimed: threading.Lock, publish: Callable[[RunStatus], None], code: int,
            status: RunStatus) -> None:
    """Publish ``status``, then end the process with ``code``; if another rescue is already
    at it, wait for that one to end the process."""
    if not claimed.acquire(blocking=False):
        threading.Event().wait()  # the other rescue ends the process
    try:
        publish(status)
        print(f"niswarm: run {status}", file=sys.stderr)
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        with contextlib.suppress(Exception):  # e.g. the command's output workers: now, not at EOF
            for child in multiprocessing.active_children():
                child.kill()
        os._exit(code)
