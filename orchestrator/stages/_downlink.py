"""The command link (base station -> agent): lost and late acceleration commands.

In base-station mode the NI controller runs at the base station and the command u_i is
sent to agent i over the radio.  :class:`CommandDownlink` is one
:class:`~._channel.ChannelBank` of m links (one loss process drawing from the command
link's one generator, ``lost(rng, m)`` per point): the command computed at point k is sent
at k, lost or not, and reaches the agent at point k + d (``delay_steps``); the agent
applies the last command it received, held over the step (zero, i.e. hover, until the
first one arrives).  The execution writes what it returns to the plants instead of the
controllers' output (a PLANT_COMMAND stage); the C kernel (``c/stage_channel.c``) does the
same on the same masks.  Counts: the channel's one definition (a command counts at the
point it is sent, the commands still in flight at the end included).
"""

from __future__ import annotations

import ctypes

import numpy as np
from numpy.typing import NDArray

from ..master import CommandPoint, NativeContext, NativeKernel, Signal
from ..results import MetricsContext, StageMetrics
from ._channel import ChannelBank, LinkGroup, LinkStatistics, LossProcess

__all__ = ["CommandDownlink"]


class CommandDownlink:
    """Delays and drops the commands on their way to the agents; holds the last received.

    Args:
        agents: number of links m (one per agent), >= 1.
        loss: which commands are lost (None: none is).
        delay_steps: latency d >= 0 [communication steps]: the command sent at point k
            arrives at point k + d.
        rng: the seeded generator of the command link's stream (drawn from only when
            ``loss`` is set: one draw of ``loss`` per command sent).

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
        groups = (LinkGroup(tuple(range(agents)), loss, rng),) if loss else ()
        self._bank = ChannelBank(links=agents, groups=groups, latency=delay_steps, first_arrives=False,
                                 lookahead=64)

    def deliver(self, command: NDArray[np.float64]) -> NDArray[np.float64]:
        """Send the controllers' (m, 3) ``command`` of the next point (0, 1, 2, ...: the
        first point the link has not carried yet) [m/s²]; return the (m, 3) command every
        agent applies over the coming step (an array this link owns and overwrites at the
        next call).

        Raises:
            ValueError: when ``command`` is not (m, 3).
        """
        if command.shape != self._bank.held.shape:
            raise ValueError(f"'command' must have shape {self._bank.held.shape} (got {command.shape})")
        return self._bank.transmit(self._bank.next_point, command)

    def command(self, point: CommandPoint) -> NDArray[np.float64]:
        """The stage: what every agent applies over the coming step (:meth:`deliver`)."""
        return self.deliver(point.command)

    def native(self, context: NativeContext) -> NativeKernel | None:
        """The link as a C kernel on the bank's masks (None for a subclass)."""
        fn = context.kernel("nsw_stage_channel")
        if type(self) is not CommandDownlink or fn is None:
            return None
        bank = self._bank
        return NativeKernel(fn, ctypes.addressof(bank.state), prepare=bank.prepare,
                            finish=bank.count, keep=(bank,))

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``downlink``, and ``commands_lost`` per agent and per group."""
        link = self.statistics().summary(context.agents)
        return StageMetrics("downlink", link, {n: {"commands_lost": a["lost"]}
                                               for n, a in link["agents"].items()})

    @property
    def applied(self) -> NDArray[np.float64]:
        """(m, 3) the command the agents apply now [m/s²] (read-only; zeros before the
        first arrival)."""
        view = self._bank.received.view()
        view.flags.writeable = False
        return view

    def statistics(self) -> LinkStatistics:
        """What the links carried so far (the channel's counts: a command counts at the
        point it is sent, lost or not)."""
        return self._bank.statistics()
