"""What an execution tells its observers: the start, every point (or block of points),
typed events (a graph change, an agent failure) and how the run ended."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ._structure import SystemStructure

__all__ = ["BlockEvent", "Observer", "RunStatus", "StartEvent", "StatusKind", "StepEvent"]


class StatusKind(enum.StrEnum):
    """How a run ended (``run.json``'s ``status_kind``)."""

    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class RunStatus:
    """How a run ended: ``kind``, a ``detail`` naming the instance and time, and the
    number of communication steps completed.  A completed run's ``detail`` lists its
    agent failures (``completed with failures: cf6 motor-stop at t = 20 s, ...``)."""

    kind: StatusKind
    detail: str = ""
    steps_completed: int = 0

    def __str__(self) -> str:
        if self.kind is StatusKind.COMPLETED and self.detail:
            return f"completed with failures: {self.detail}"
        return f"{self.kind.value}: {self.detail}" if self.detail else self.kind.value


def _read_only(array: NDArray[np.float64]) -> NDArray[np.float64]:
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, slots=True)
class StartEvent:
    """Given to ``Observer.on_start`` once every slave is initialised.

    Attributes:
        structure: the frozen system structure being run.
        extras: names of the extra plant outputs of each :class:`StepEvent` (``q.w`` ...
            ``q.z`` and ``thrust.1..4`` when every plant has them), in column order.
    """

    structure: SystemStructure
    extras: tuple[str, ...]


class StepEvent(NamedTuple):  # a NamedTuple: immutable and cheap to make at every point
    """One communication point after the exchange and before the step; read-only views
    that are overwritten at the next point (copy what you keep).

    Attributes:
        k: communication point index; t: its time t0 + k h [s].
        y: (m, 3) true positions [m]; y_measured: (m, 3) what the base station measured
            (after every manipulator) [m]; xi: (m, 3) controller inputs [m];
        u: (m, 3) acceleration commands [m/s²]; h: (m, 3) formation offsets [m];
        r: (tau, 3) target positions [m]; extra: (m, n_extra) the plant outputs named by
            :attr:`StartEvent.extras`.  Agents are ordered group by group.
    """

    k: int
    t: float
    y: NDArray[np.float64]
    y_measured: NDArray[np.float64]
    xi: NDArray[np.float64]
    u: NDArray[np.float64]
    h: NDArray[np.float64]
    r: NDArray[np.float64]
    extra: NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class BlockEvent:
    """Consecutive communication points ``k0 .. k0 + count - 1`` at once (C block path):
    the fields of :class:`StepEvent` with a leading point axis, read-only views
    overwritten by the next block.

    Attributes:
        k0: first point; count: number of points; t: (count,) times t0 + k h [s];
        y, y_measured, xi, u, h: (count, m, 3); r: (count, tau, 3); extra: (count, m, n_extra).
    """

    k0: int
    count: int
    t: NDArray[np.float64]
    y: NDArray[np.float64]
    y_measured: NDArray[np.float64]
    xi: NDArray[np.float64]
    u: NDArray[np.float64]
    h: NDArray[np.float64]
    r: NDArray[np.float64]
    extra: NDArray[np.float64]


class Observer(Protocol):
    """Watches an execution (the recorder, a progress line, a test probe)."""

    def on_start(self, event: StartEvent) -> None:
        """Once, after every slave is initialised and before the first point."""

    def on_step(self, event: StepEvent) -> None:
        """At every communication point, after the exchange.

        An observer may also define ``on_block(event: BlockEvent)``, which then replaces
        ``on_step``; when every observer has it, the C loop runs many points per call."""

    def on_end(self, status: RunStatus) -> None:
        """Once, after every slave is freed (also after a failure or Ctrl-C).

        An observer may also define ``on_event(event)``: it then receives the typed events
        of the run (:class:`~niswarm.orchestrator.master.GraphChanged`,
        :class:`~niswarm.orchestrator.master.AgentFailed`) as they happen."""
