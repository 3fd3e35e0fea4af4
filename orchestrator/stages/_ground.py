"""The ground: an agent that reaches the floor has crashed and rests there.

:class:`Ground` is the stage of the scenario's ``[world]`` (``ground = true``, the default):
a WORLD stage (``_stage.py``), so it sees the plants' outputs before anything else — the
position guard, the recorder, every other stage:

- contact: agent i crashes at the first point k at which its true height is below the
  floor by more than :data:`CONTACT_DEPTH`, z_k < ground_height - CONTACT_DEPTH.  The depth
  keeps take-off and a touch-down from being crashes: a vehicle that starts on the floor
  (z = 0) or lands on it under the landing law sags or rounds off by millimetres, never a
  centimetre, while a fall reaches that depth within one step (at 1 m/s: 10 ms);
- from k on its row of plant outputs is held at the crash point's, with z = ground_height
  (so the recorded position, the replays, the base station's measurement and the command
  stages all see it on the floor; its attitude and thrusts as at the impact).  Its FMU is
  still stepped (an FMU cannot be paused), but nothing reads it any more;
- an :class:`~niswarm.orchestrator.master.AgentCrashed` event (an ``AgentFailed``: the
  recorder's ``failed_at``, so the figures leave it out from then on like a failed agent),
  the run's status (``completed with failures: cf6 crashed at t = 20.43 s ...``) and
  ``metrics.json``'s ``crashes`` (agent, time, where, impact speed).

The graph: a crashed agent is not removed by the ground.  An agent that a ``[[failures]]``
entry fails (motor-stop) is removed at that failure's detection, crash or not; an agent
that crashes without a failure (a plant that cannot fly) stays in the graph at its floor
position, as the base station sees it (docs/realism.md).

The contact law runs also as a C kernel (``c/stage_ground.c``) with the same IEEE
operations, sharing this stage's state.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..master import AgentCrashed, NativeContext, NativeKernel, Signal, SystemStructure, WorldPoint
from ..results import MetricsContext, StageMetrics
from ..scenario import CONTACT_DEPTH

__all__ = ["Ground"]


class _GroundState(ctypes.Structure):  # nsw_ground_state in c/stage_ground.c
    _fields_ = [("floor", ctypes.c_double), ("depth", ctypes.c_double), ("h", ctypes.c_double),
                ("width", ctypes.c_size_t), ("k_crash", ctypes.c_void_p), ("rest", ctypes.c_void_p),
                ("prev", ctypes.c_void_p), ("started", ctypes.c_void_p), ("speed", ctypes.c_void_p)]


class Ground:
    """The floor at z = ``height`` [m] (see the module docstring).

    Args:
        structure: the run's system structure (agent names, time grid).
        height: the floor's height [m] (ENU, +z up).

    Attributes:
        k_crash: (m,) the point at which each agent crashed (-1: it flies).
        speed: (m,) its impact speed [m/s] (backward difference of its true positions over
            the last step; NaN when it crashed at the first point).
    """

    signal = Signal.WORLD

    def __init__(self, structure: SystemStructure, height: float = 0.0) -> None:
        self.structure = structure
        self.height = float(height)
        m = structure.m
        self.k_crash = np.full(m, -1, dtype=np.int64)
        self.speed = np.full(m, np.nan)
        self._prev = np.zeros((m, 3))  # the true positions of the last point
        self._started = np.zeros(m, dtype=np.uint8)
        self._rest: NDArray[np.float64] | None = None  # (m, n) the rows held
        self._reported = np.zeros(m, dtype=bool)

    def _rows(self, width: int) -> NDArray[np.float64]:
        if self._rest is None:
            self._rest = np.zeros((self.structure.m, width))
        if self._rest.shape[1] != width:
            raise ValueError(f"the ground holds rows of {self._rest.shape[1]} plant outputs "
                             f"(got {width})")
        return self._rest

    # ------------------------------------------------------------------ the stage
    def world(self, point: WorldPoint) -> NDArray[np.float64]:
        """The plant outputs with every crashed agent's row held on the floor."""
        out = np.array(point.outputs)
        self.contact(point.k, out)
        return out

    def contact(self, k: int, rows: NDArray[np.float64]) -> None:
        """The contact law at point ``k`` on the (m, n) plant outputs ``rows``, in place
        (the C kernel makes the same IEEE operations): a crashed agent's row is its rest
        row; else z < floor - depth crashes it (rest row = its row with z = floor; speed =
        sqrt((d_x² + d_y²) + d_z²) / h of d = y - y_prev); else y_prev = y."""
        rest = self._rows(rows.shape[1])
        below = rows[:, 2] < self.height - CONTACT_DEPTH  # (a NaN height is no contact)
        if self.k_crash.max() < 0 and not below.any():  # the usual point: nobody on the floor
            self._prev[:] = rows[:, :3]
            self._started.fill(1)
            return
        held = (self.k_crash >= 0) & (self.k_crash <= k)
        hit = below & ~held
        flying = ~(held | hit)
        np.copyto(self._prev, rows[:, :3], where=flying[:, None])
        np.copyto(self._started, 1, where=flying)
        np.copyto(rows, rest, where=held[:, None])
        if hit.any():  # the crashes of this point
            self.k_crash[hit] = k
            timed = hit & (self._started != 0)
            d = rows[timed, :3] - self._prev[timed]
            h = self.structure.step
            self.speed[timed] = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]) / h
            rows[hit, 2] = self.height
            rest[hit] = rows[hit]

    def native(self, context: NativeContext) -> NativeKernel | None:
        """The contact law as a C kernel (None for a subclass), on this stage's state."""
        fn = context.kernel("nsw_stage_ground")
        if type(self) is not Ground or fn is None:
            return None
        rest = self._rows(len(context.outputs))
        state = _GroundState(self.height, CONTACT_DEPTH, self.structure.step, rest.shape[1],
                             self.k_crash.ctypes.data, rest.ctypes.data, self._prev.ctypes.data,
                             self._started.ctypes.data, self.speed.ctypes.data)
        return NativeKernel(fn, ctypes.addressof(state), keep=(state,))

    def events(self, upto: int) -> list[AgentCrashed]:
        """The crashes at points <= ``upto`` not reported yet, in agent order."""
        new = np.flatnonzero((self.k_crash >= 0) & (self.k_crash <= upto) & ~self._reported)
        self._reported[new] = True
        s = self.structure
        return [AgentCrashed(int(self.k_crash[i]), s.time(int(self.k_crash[i])), int(i)) for i in new]

    # ------------------------------------------------------------------ results
    def crashes(self, upto: int | None = None) -> list[dict[str, Any]]:
        """One entry per crash at a point <= ``upto``, by time then agent (None: every crash
        reported to the observers, i.e. at a point they saw: not one at the point a run
        stopped at before it was delivered)."""
        s = self.structure
        mask = (self.k_crash >= 0) & (self._reported if upto is None else self.k_crash <= upto)
        out = []
        for i in sorted(np.flatnonzero(mask),
                        key=lambda i: (self.k_crash[i], i)):
            rest = self._rest[i] if self._rest is not None else np.zeros(3)
            speed = float(self.speed[i])
            out.append({"agent": s.agent_names[i], "t_crash_s": s.time(int(self.k_crash[i])),
                        "position": [float(rest[0]), float(rest[1]), float(rest[2])],
                        "impact_speed_m_s": speed if math.isfinite(speed) else None})
        return out

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``crashes``: each agent that hit the ground within the recording (no block when
        none did: a run nobody crashes in writes the metrics it wrote without a ground)."""
        t_end = float(context.recording.t[-1])
        crashes = [c for c in self.crashes() if c["t_crash_s"] <= t_end + 1e-9]
        return StageMetrics("crashes", crashes or None)

    def run_info(self) -> dict[str, Any]:
        """``run.json``'s ``crashes`` (nothing when nobody crashed)."""
        crashes = self.crashes()
        return {"crashes": crashes} if crashes else {}

    def status_detail(self, steps_completed: int) -> str:
        """The crashes in one line, for a completed run's status."""
        return "; ".join(f"{c['agent']} crashed into the ground at t = {c['t_crash_s']:.6g} s"
                         for c in self.crashes(steps_completed))
