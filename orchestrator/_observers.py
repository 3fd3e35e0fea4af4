"""Observers of an execution: the time-series recorder and the progress line."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from ._execution import ATTITUDE_OUTPUTS, THRUST_OUTPUTS, Execution, RunStatus

__all__ = ["Recorder", "Recording", "Progress"]


@dataclass(frozen=True, slots=True)
class Recording:
    """What was recorded, trimmed to the completed communication points.

    Shapes: t (n,), y/xi/u/h/e/c (n, m, 3), r (n, tau, 3), q (n, m, 4) wxyz or None,
    thrust (n, m, 4) or None.  ``e = y - h - c`` with ``c = eta r`` (each agent's
    assigned formation centre).
    """

    t: np.ndarray
    y: np.ndarray
    xi: np.ndarray
    u: np.ndarray
    h: np.ndarray
    r: np.ndarray
    c: np.ndarray
    e: np.ndarray
    q: np.ndarray | None
    thrust: np.ndarray | None


class Recorder:
    """Keeps every ``every``-th communication point in preallocated arrays."""

    def __init__(self, *, every: int = 1) -> None:
        self.every = every
        self.count = 0
        self.started = False

    def on_start(self, ex: Execution) -> None:
        s = ex.structure
        n = s.n_steps // self.every + 1
        m, tau = s.m, len(s.topology.targets)
        self.t = np.zeros(n)
        self.y, self.xi, self.u, self.h = (np.zeros((n, m, 3)) for _ in range(4))
        self.r = np.zeros((n, tau, 3))
        self.extra = np.zeros((n, m, len(ex.extras)))
        self.extras = ex.extras
        self.eta = s.eta
        self.started = True

    def on_step(self, ex: Execution, k: int) -> None:
        if k % self.every:
            return
        j = self.count
        self.t[j] = ex.structure.time(k)
        self.y[j], self.xi[j], self.u[j], self.h[j] = ex.Y, ex.XI, ex.U, ex.H
        self.r[j] = ex.R
        self.extra[j] = ex.EXTRA
        self.count = j + 1

    def on_end(self, ex: Execution, status: RunStatus) -> None:
        pass

    def recording(self) -> Recording | None:
        """The recorded points, or None when the execution never started."""
        if not self.started:
            return None
        n = self.count
        y, h, r = self.y[:n], self.h[:n], self.r[:n]
        c = np.einsum("ik,nkd->nid", self.eta, r)
        q = thrust = None
        names = list(self.extras)
        if set(ATTITUDE_OUTPUTS) <= set(names):
            q = self.extra[:n, :, [names.index(v) for v in ATTITUDE_OUTPUTS]]
        if set(THRUST_OUTPUTS) <= set(names):
            thrust = self.extra[:n, :, [names.index(v) for v in THRUST_OUTPUTS]]
        return Recording(self.t[:n], y, self.xi[:n], self.u[:n], h, r, c, y - h - c, q, thrust)


class Progress:
    """Simulated time and real-time factor on one terminal line (only on a TTY)."""

    def __init__(self, *, stream: TextIO | None = None, interval: float = 0.5) -> None:
        self.stream = stream or sys.stderr
        self.interval = interval
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())

    def on_start(self, ex: Execution) -> None:
        self.wall0 = self.last = time.perf_counter()

    def on_step(self, ex: Execution, k: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < self.interval and k < ex.structure.n_steps:
            return
        self.last = now
        s = ex.structure
        sim = k * s.step
        rtf = sim / max(now - self.wall0, 1e-9)
        width = 30
        done = int(width * k / max(s.n_steps, 1))
        self.stream.write(f"\r[{'#' * done}{'.' * (width - done)}] t = {s.time(k):8.2f} / "
                          f"{s.time(s.n_steps):.2f} s  real-time factor {rtf:7.2f}x")
        self.stream.flush()

    def on_end(self, ex: Execution, status: RunStatus) -> None:
        if self.enabled:
            self.stream.write(f"\n{status}\n")
            self.stream.flush()
