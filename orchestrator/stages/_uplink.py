"""The uplink: every agent's position report to the base station (a MEASURED stage).

One :class:`~._channel.ChannelBank` of m links (link i: agent i's reports), all losing by
one loss process that draws from the radio's one generator (``lost(rng, m)`` at each report
point), a report every ``every`` points, no latency (the latency is
:class:`~._position.PositionDelay`, after this stage).  A report lost, or a point without
one, leaves the base station holding the last value it received.  The C kernel
(``c/stage_channel.c``) runs the same hold on the same masks.
"""

from __future__ import annotations

import ctypes

import numpy as np
from numpy.typing import NDArray

from ..master import Measurement, NativeContext, NativeKernel, Signal
from ..results import MetricsContext, StageMetrics
from ._channel import ChannelBank, LinkGroup, LinkStatistics, LossProcess

__all__ = ["RadioLink"]


class RadioLink:
    """Holds the last received position of every agent (the uplink).

    Args:
        loss: which reports are lost (None: none is).
        every: a report per agent every ``every`` communication steps, >= 1; the one at the
            first point always arrives and is not counted.
        rng: the seeded generator of the radio stream (drawn from only when ``loss`` is set).

    Raises:
        ValueError: when ``every`` < 1.
    """

    signal = Signal.MEASURED

    def __init__(self, *, loss: LossProcess | None, every: int = 1,
                 rng: np.random.Generator) -> None:
        if every < 1:
            raise ValueError(f"'every' must be >= 1 (got {every})")
        self.loss, self.every, self.rng = loss, every, rng
        self._bank: ChannelBank | None = None

    def channel(self, m: int) -> ChannelBank:
        """The m links (made at the first use; ``m`` must not change)."""
        if self._bank is None:
            groups = (LinkGroup(tuple(range(m)), self.loss, self.rng),) if self.loss else ()
            self._bank = ChannelBank(links=m, groups=groups, every=self.every, first_arrives=True,
                                     lookahead=64)
        elif self._bank.n != m:
            raise ValueError(f"the radio has {self._bank.n} links, not {m}")
        return self._bank

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        return self.channel(point.measured.shape[0]).transmit(point.k, point.measured)

    def native(self, context: NativeContext) -> NativeKernel | None:
        """The hold as a C kernel on the bank's masks (None for a subclass)."""
        fn = context.kernel("nsw_stage_channel")
        if type(self) is not RadioLink or fn is None:
            return None
        bank = self.channel(context.m)
        return NativeKernel(fn, ctypes.addressof(bank.state), prepare=bank.prepare,
                            finish=bank.count, keep=(bank,))

    def statistics(self) -> LinkStatistics:
        """What the links carried so far (zeros before the first call)."""
        if self._bank is None:
            return LinkStatistics((), (), ())
        return self._bank.statistics()

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``radio``, and ``packets_lost`` per agent (its reports lost) and per group."""
        radio = self.statistics().summary(context.agents)
        return StageMetrics("radio", radio, {n: {"packets_lost": a["lost"]}
                                             for n, a in radio["agents"].items()})
