"""The radio between the agents and the base station: lost and infrequent position reports.

One :class:`RadioLink` manipulator models every agent's link at once (the links are
independent: one loss process state per agent).  A report is sent every ``every``
communication steps; a report that is lost, or a step without one, leaves the base
station holding the last value it received.  The latency is a separate manipulator
(:class:`~niswarm.orchestrator.master.PositionDelay`) after this one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ..master import Measurement, Signal
from ..results import MetricsContext, StageMetrics

__all__ = ["BernoulliLoss", "GilbertElliottLoss", "LinkStatistics", "LossProcess", "RadioLink"]


class LossProcess(Protocol):
    """Decides which of m packets sent at one step are lost."""

    def lost(self, rng: np.random.Generator, m: int) -> NDArray[np.bool_]:
        """(m,) True where the packet is lost; draws only from ``rng``."""
        ...


class BernoulliLoss:
    """Each packet is lost independently with probability ``p``.

    Args:
        p: loss probability per packet, 0 <= p < 1.

    Raises:
        ValueError: when ``p`` is outside [0, 1).
    """

    def __init__(self, *, p: float) -> None:
        if not 0.0 <= p < 1.0:
            raise ValueError(f"'p' must be in [0, 1) (got {p})")
        self.p = p

    def lost(self, rng: np.random.Generator, m: int) -> NDArray[np.bool_]:
        return rng.random(m) < self.p


class GilbertElliottLoss:
    """Bursty loss: a two-state (good, bad) Markov chain per link.

    At each packet the link loses it with ``loss_good`` or ``loss_bad`` (its current
    state), then moves good -> bad with ``p_good_to_bad`` and bad -> good with
    ``p_bad_to_good``.  The first state of every link is drawn from the chain's stationary
    law, P(bad) = p_gb / (p_gb + p_bg), so the loss rate is stationary from the start:
    ``loss_good (1 - P(bad)) + loss_bad P(bad)``.  Two uniforms per link per packet.

    Args:
        p_good_to_bad, p_bad_to_good: transition probabilities per packet (p_bg > 0).
        loss_good, loss_bad: loss probability in each state, in [0, 1].

    Raises:
        ValueError: on a probability outside its range.
    """

    def __init__(self, *, p_good_to_bad: float, p_bad_to_good: float,
                 loss_good: float = 0.0, loss_bad: float = 1.0) -> None:
        for name, value in (("p_good_to_bad", p_good_to_bad), ("loss_good", loss_good),
                            ("loss_bad", loss_bad)):
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"'{name}' must be in [0, 1] (got {value})")
        if not 0.0 < p_bad_to_good <= 1.0:
            raise ValueError(f"'p_bad_to_good' must be in (0, 1] (got {p_bad_to_good})")
        self.p_gb, self.p_bg = p_good_to_bad, p_bad_to_good
        self.loss_good, self.loss_bad = loss_good, loss_bad
        self._bad: NDArray[np.bool_] | None = None

    @property
    def stationary_bad(self) -> float:
        """P(bad) of the stationary chain."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def loss_rate(self) -> float:
        """The stationary loss probability per packet."""
        pi = self.stationary_bad
        return self.loss_good * (1.0 - pi) + self.loss_bad * pi

    def lost(self, rng: np.random.Generator, m: int) -> NDArray[np.bool_]:
        if self._bad is None:
            self._bad = rng.random(m) < self.stationary_bad
        u = rng.random((2, m))
        lost = u[0] < np.where(self._bad, self.loss_bad, self.loss_good)
        self._bad = np.where(self._bad, u[1] >= self.p_bg, u[1] < self.p_gb)
        return lost


@dataclass(frozen=True, slots=True)
class LinkStatistics:
    """Counts per agent link, in agent order: reports ``sent`` and ``lost``, and the
    ``longest_burst`` of consecutive lost reports."""

    sent: tuple[int, ...]
    lost: tuple[int, ...]
    longest_burst: tuple[int, ...]

    def summary(self, agents: tuple[str, ...]) -> dict[str, object]:
        """``metrics.json``'s ``radio`` entry: totals, and per agent (named by ``agents``,
        in link order) ``sent``, ``lost``, ``loss_rate`` and ``longest_burst``."""
        def rate(lost: int, sent: int) -> float:
            return lost / sent if sent else 0.0

        sent, lost = sum(self.sent), sum(self.lost)
        return {"sent": sent, "lost": lost, "loss_rate": rate(lost, sent),
                "agents": {name: {"sent": s, "lost": n, "loss_rate": rate(n, s),
                                  "longest_burst": b}
                           for name, s, n, b in zip(agents, self.sent, self.lost,
                                                    self.longest_burst)}}


class RadioLink:
    """Holds the last received position of every agent (the uplink: a MEASURED stage).

    Args:
        loss: which reports are lost (None: none is).
        every: a report per agent every ``every`` communication steps, >= 1; the one at the
            first call (k = 0) always arrives and is not counted.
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
        self._held = np.zeros((0, 3))
        self._sent = self._lost = self._burst = self._longest = np.zeros(0, dtype=np.int64)
        self._first: int | None = None

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if self._first is None:
            m = point.measured.shape[0]
            self._held = point.measured.copy()
            self._sent, self._lost, self._burst, self._longest = (
                np.zeros(m, dtype=np.int64) for _ in range(4))
            self._first = point.k
            return self._held
        if (point.k - self._first) % self.every:
            return self._held
        m = self._held.shape[0]
        lost = self.loss.lost(self.rng, m) if self.loss else np.zeros(m, dtype=bool)
        arrived = ~lost
        self._held[arrived] = point.measured[arrived]
        self._sent += 1
        self._lost += lost
        self._burst = np.where(lost, self._burst + 1, 0)
        np.maximum(self._longest, self._burst, out=self._longest)
        return self._held

    def statistics(self) -> LinkStatistics:
        """What the links carried so far (zeros before the first call)."""
        return LinkStatistics(tuple(int(v) for v in self._sent), tuple(int(v) for v in self._lost),
                              tuple(int(v) for v in self._longest))

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``radio``, and ``packets_lost`` per agent (its reports lost) and per group."""
        radio = self.statistics().summary(context.agents)
        return StageMetrics("radio", radio, {n: {"packets_lost": a["lost"]}
                                             for n, a in radio["agents"].items()})
