"""The command link (base station -> agent): lost and late acceleration commands.

In base-station mode the NI controller runs at the base station and the command u_i is
sent to agent i over the radio.  :class:`CommandDownlink` models every agent's link at
once (independent links: one loss process state per agent).  The command computed at
point k reaches the agent at point k + d (``delay_steps``) unless it is lost; the agent
applies the last command it received, held over the step (zero, i.e. hover, until the
first one arrives).  The execution writes what it returns to the plants instead of the
controllers' output (a PLANT_COMMAND stage).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..master import CommandPoint, Signal
from ..results import MetricsContext, StageMetrics
from ._channel import LinkStatistics, LossProcess

__all__ = ["CommandDownlink"]


class CommandDownlink:
    """Delays and drops the commands on their way to the agents; holds the last received.

    Args:
        agents: number of links m (one per agent), >= 1.
        loss: which commands are lost (None: none is).
        delay_steps: latency d >= 0 [communication steps]: the command sent at point k
            arrives at point k + d.
        rng: the seeded generator of the command link's stream (drawn from only when
            ``loss`` is set: one draw of ``loss`` per arriving command).

    Raises:
        ValueError: when ``agents`` < 1 or ``delay_steps`` < 0.
    """

    signal = Signal.PLANT_COMMAND

    def __init__(self, *, agents: int, loss: LossProcess | None, delay_steps: int = 0,
                 rng: np.random.Generator) -> None:
        if agents < 1:
            raise ValueError(f"'agents' must be >= 1 (got {agents})")
        if delay_steps < 0:
            raise ValueError(f"'delay_steps' must be >= 0 (got {delay_steps})")
        self.loss, self.delay_steps, self.rng = loss, delay_steps, rng
        self._buffer = np.zeros((delay_steps + 1, agents, 3))  # sent commands, a ring of d + 1
        self._held = np.zeros((agents, 3))  # zero (hover) until the first command arrives
        self._sent, self._lost, self._burst, self._longest = (
            np.zeros(agents, dtype=np.int64) for _ in range(4))
        self._calls = 0

    def deliver(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """Send the controllers' (m, 3) ``command`` of this point [m/s²]; return the (m, 3)
        command every agent applies over the coming step (an array this link owns and
        overwrites at the next call).

        Raises:
            ValueError: when ``command`` is not (m, 3).
        """
        if command.shape != self._held.shape:
            raise ValueError(f"'command' must have shape {self._held.shape} (got {command.shape})")
        n, d = self._calls, self.delay_steps
        self._buffer[n % (d + 1)] = command
        self._calls += 1
        if n < d:  # nothing has arrived yet
            return self._held
        m = self._held.shape[0]
        lost = self.loss.lost(self.rng, m) if self.loss else np.zeros(m, dtype=bool)
        arrived = ~lost
        self._held[arrived] = self._buffer[(n - d) % (d + 1)][arrived]
        self._sent += 1
        self._lost += lost
        self._burst = np.where(lost, self._burst + 1, 0)
        np.maximum(self._longest, self._burst, out=self._longest)
        return self._held

    def command(self, point: CommandPoint) -> NDArray[np.float64]:
        """The stage: what every agent applies over the coming step (:meth:`deliver`)."""
        return self.deliver(point.command)

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``downlink``, and ``commands_lost`` per agent and per group."""
        link = self.statistics().summary(context.agents)
        return StageMetrics("downlink", link, {n: {"commands_lost": a["lost"]}
                                               for n, a in link["agents"].items()})

    @property
    def applied(self) -> NDArray[np.float64]:
        """(m, 3) the command the agents apply now [m/s²] (read-only; zeros before the
        first :meth:`deliver`)."""
        view = self._held.view()
        view.flags.writeable = False
        return view

    def statistics(self) -> LinkStatistics:
        """What the links carried so far: a command counts once its arrival point is
        reached (``sent``), lost or not."""
        return LinkStatistics(tuple(int(v) for v in self._sent), tuple(int(v) for v in self._lost),
                              tuple(int(v) for v in self._longest))
