"""The radio channel: one vectorised model for the uplink, the command link and the peer links.

A :class:`ChannelBank` is n independent links seen at every communication point k.  Link n

- *sends* a message at the points k with ``(k - first) % every[n] == 0`` while it is active
  (``first``: the bank's first point); with ``first_arrives`` the message of the first point
  always arrives and is not counted (uplink, peer links: the receiver knows where the agents
  start), without it (command link) that message is sent like every other;
- *loses* a sent message by its loss process (:class:`BernoulliLoss`,
  :class:`GilbertElliottLoss` or any :class:`LossProcess`), drawing from one seeded
  generator per *group* of links: one for all m agents (uplink, command link: a *bank*
  stream, ``lost(rng, m)`` once per message point), or one per link (peer links);
- *holds* ``held[n]``, the last message that arrived (zeros before the first);
- *delivers* ``received[n] = held[n]`` of ``latency[n]`` points ago (a ring of
  ``max(latency) + 1`` slots; before ``latency`` points have passed: with
  ``first_arrives`` the first message, else zeros).

The loss of a link's c-th sent message depends only on c (the c-th outcome of its group's
stream: a Bernoulli link's c-th uniform, a Gilbert–Elliott chain per packet), so outcomes
are drawn ahead in blocks (:data:`DRAW_AHEAD` messages) with the same generator calls, in
the same order, as one call per message.  The per-point masks (which links send, which
lose) are made once per point, memoised until the statistics count them, so the Python
reference path (:meth:`ChannelBank.transmit`) and the C kernels (``c/niswarm_channel.h``,
state :class:`ChannelState`, filled by :meth:`ChannelBank.prepare`) see the same masks and
share ``held``, the ring and ``received`` (one truth).

**Counts** (:class:`LinkStatistics`, the one definition for every link): ``sent`` counts the
messages a link sends (not the first with ``first_arrives``), at the point they are sent;
``lost`` those of them its loss process drops; ``longest_burst`` the longest run of
consecutive lost messages of the link (points where it does not send neither break nor
extend a run).  A message still in flight at the end of the run is counted.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

__all__ = ["DRAW_AHEAD", "BernoulliLoss", "Channel", "ChannelBank", "ChannelState",
           "GilbertElliottLoss", "LinkGroup", "LinkStatistics", "LossProcess", "draw_losses"]

DRAW_AHEAD = 128  # messages whose outcomes a group draws at once (the same stream as one by one)


class LossProcess(Protocol):
    """Decides which of m packets sent at one step are lost."""

    def lost(self, rng: np.random.Generator, m: int) -> NDArray[np.bool_]:
        """(m,) True where the packet is lost; draws only from ``rng``."""
        ...


class BernoulliLoss:
    """Each packet is lost independently with probability ``p`` (one uniform per packet).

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

    def lost_many(self, rng: np.random.Generator, count: int, m: int) -> NDArray[np.bool_]:
        """(count, m): ``count`` successive :meth:`lost` calls at once (the same draws)."""
        return rng.random((count, m)) < self.p


class GilbertElliottLoss:
    """Bursty loss: a two-state (good, bad) Markov chain per link.

    At each packet the link loses it with ``loss_good`` or ``loss_bad`` (its current
    state), then moves good -> bad with ``p_good_to_bad`` and bad -> good with
    ``p_bad_to_good``.  The first state of every link is drawn from the chain's stationary
    law, P(bad) = p_gb / (p_gb + p_bg), so the loss rate is stationary from the start:
    ``loss_good (1 - P(bad)) + loss_bad P(bad)``.  m uniforms for the first states (at the
    first call), then two per link per packet (``rng.random((2, m))``).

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

    @property
    def mean_burst(self) -> float:
        """The mean length of a stay in the bad state [packets]: 1 / p_bg."""
        return 1.0 / self.p_bg

    def lost(self, rng: np.random.Generator, m: int) -> NDArray[np.bool_]:
        return self.lost_many(rng, 1, m)[0]

    def lost_many(self, rng: np.random.Generator, count: int, m: int) -> NDArray[np.bool_]:
        """(count, m): ``count`` successive :meth:`lost` calls at once (the same draws:
        ``rng.random((count, 2, m))`` is ``count`` draws of ``rng.random((2, m))``).

        The chain is stepped without a loop: the next state is ``u1 >= p_bg`` from bad and
        ``u1 < p_gb`` from good; where the two agree the state is reset to that value,
        where only the second holds it flips, else it stays; so a state is the value of
        the last reset (or the first state) flipped once per flip since."""
        if count == 0:
            return np.zeros((0, m), dtype=bool)
        if self._bad is None:
            self._bad = rng.random(m) < self.stationary_bad
        u = rng.random((count, 2, m))
        from_good, from_bad = u[:, 1] < self.p_gb, u[:, 1] >= self.p_bg
        reset, flip = from_good == from_bad, from_good & ~from_bad
        idx = np.arange(count)[:, None]
        last = np.maximum.accumulate(np.where(reset, idx, -1), axis=0)  # the last reset <= t
        at = np.maximum(last, 0), np.arange(m)[None, :]
        flips = np.cumsum(flip, axis=0)
        since = flips - np.where(last >= 0, flips[at], 0)  # flips in (last reset, t]
        after = np.where(last >= 0, from_good[at], self._bad[None, :]) ^ (since % 2 == 1)
        state = np.concatenate([self._bad[None, :], after[:-1]])  # the state at message t
        self._bad = after[-1].copy()
        return u[:, 0] < np.where(state, self.loss_bad, self.loss_good)


def draw_losses(loss: LossProcess, rng: np.random.Generator, count: int, m: int) -> NDArray[np.bool_]:
    """(count, m): the outcomes of ``count`` successive ``loss.lost(rng, m)`` calls (with
    ``lost_many`` when the process has it: the same draws at once)."""
    many = getattr(loss, "lost_many", None)
    if callable(many):
        return np.asarray(many(rng, count, m), dtype=bool).reshape(count, m)
    out = np.zeros((count, m), dtype=bool)
    for c in range(count):
        out[c] = loss.lost(rng, m)
    return out


@dataclass(frozen=True, slots=True, eq=False)
class Channel:
    """One directed link's radio (decentralised mode): ``loss`` (None: every message
    arrives), ``latency`` [communication steps] >= 0, a message every ``every`` >= 1
    steps, and the link's own seeded generator ``rng`` (drawn from only when ``loss`` is
    set)."""

    loss: LossProcess | None
    latency: int
    every: int
    rng: np.random.Generator


@dataclass(frozen=True, slots=True, eq=False)
class LinkGroup:
    """Links that draw their losses from one generator: ``links`` (indices in the bank, in
    the order of ``loss.lost(rng, len(links))``'s columns), their ``loss`` process and
    ``rng``.  The links of a group send at the same points (one ``every``)."""

    links: tuple[int, ...]
    loss: LossProcess
    rng: np.random.Generator


@dataclass(frozen=True, slots=True)
class LinkStatistics:
    """Counts per link, in link order (the module's one definition): messages ``sent``
    and ``lost`` and the ``longest_burst`` of consecutive lost messages.

    ``sinks``: the agent each link serves (its counts are that agent's); ``links``: the
    (source, sink) agent names of each link when links join two agents (peer links), else
    empty (an agent's own uplink or command link).
    """

    sent: tuple[int, ...]
    lost: tuple[int, ...]
    longest_burst: tuple[int, ...]
    sinks: tuple[str, ...] = ()
    links: tuple[tuple[str, str], ...] = ()

    def summary(self, agents: Sequence[str]) -> dict[str, object]:
        """``metrics.json``'s entry: totals ``sent``, ``lost``, ``loss_rate``; with
        :attr:`links`, per link ``"source->sink"`` the same and ``longest_burst``; and per
        agent (every one of ``agents``) the same over the links it is the sink of (the
        longest burst of any of them).  Without :attr:`sinks`, link n is ``agents[n]``'s."""
        def rate(lost: int, sent: int) -> float:
            return lost / sent if sent else 0.0

        def entry(sent: int, lost: int, burst: int) -> dict[str, object]:
            return {"sent": sent, "lost": lost, "loss_rate": rate(lost, sent), "longest_burst": burst}

        sinks = self.sinks or tuple(agents[:len(self.sent)])
        per_agent = {name: [0, 0, 0] for name in agents}
        for sink, s, n, b in zip(sinks, self.sent, self.lost, self.longest_burst):
            acc = per_agent[sink]
            acc[0], acc[1], acc[2] = acc[0] + s, acc[1] + n, max(acc[2], b)
        sent, lost = sum(self.sent), sum(self.lost)
        out: dict[str, object] = {"sent": sent, "lost": lost, "loss_rate": rate(lost, sent)}
        if self.links:
            out["links"] = {f"{a}->{b}": entry(s, n, lb) for (a, b), s, n, lb in
                            zip(self.links, self.sent, self.lost, self.longest_burst)}
        out["agents"] = {name: entry(*acc) for name, acc in per_agent.items()}
        return out


class ChannelState(ctypes.Structure):  # nsw_channel in c/niswarm_channel.h
    _fields_ = [("k0", ctypes.c_int64), ("first", ctypes.c_int64), ("slots", ctypes.c_int64),
                ("fill_first", ctypes.c_int64), ("n", ctypes.c_int64),
                ("arrives", ctypes.c_void_p), ("latency", ctypes.c_void_p),
                ("held", ctypes.c_void_p), ("ring", ctypes.c_void_p), ("received", ctypes.c_void_p)]


class _Outcomes:
    """A group's future message outcomes, drawn :data:`DRAW_AHEAD` messages at a time."""

    def __init__(self, group: LinkGroup) -> None:
        self.group = group
        self._queue = np.zeros((0, len(group.links)), dtype=bool)

    def take(self, count: int) -> NDArray[np.bool_]:
        """(count, len(links)): the outcomes of the group's next ``count`` messages."""
        if count > len(self._queue):
            more = max(DRAW_AHEAD, count - len(self._queue))
            g = self.group
            self._queue = np.concatenate([self._queue, draw_losses(g.loss, g.rng, more, len(g.links))])
        out, self._queue = self._queue[:count], self._queue[count:]
        return out

    def give_back(self, outcomes: NDArray[np.bool_]) -> None:
        """Put ``outcomes`` (taken last, in order) back at the front of the queue."""
        self._queue = np.concatenate([outcomes, self._queue])


class _SingleLinks:
    """The future outcomes of links that each have a stream of their own, vectorised: a
    table (links, width) of outcomes with a read position per link, refilled
    :data:`DRAW_AHEAD` messages at a time per link from its own generator."""

    def __init__(self, groups: Sequence[LinkGroup]) -> None:
        self.groups = tuple(groups)
        self.links = np.array([g.links[0] for g in groups], dtype=np.intp)
        self._table = np.zeros((len(groups), 0), dtype=bool)
        self._next = np.zeros(len(groups), dtype=np.intp)
        self._len = np.zeros(len(groups), dtype=np.intp)

    def take(self, sending: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(count, links): each sending link's next outcomes, in point order (False where
        a link does not send)."""
        need = sending.sum(axis=0)
        if not need.any():
            return np.zeros_like(sending)
        if (self._next + need > self._len).any():
            self._refill(need)
        rank = np.maximum(np.cumsum(sending, axis=0) - 1 + self._next, 0)  # read only where sent
        out = self._table[np.arange(len(self.groups))[None, :], rank] & sending
        self._next += need
        return out

    def give_back(self, outcomes: Sequence[NDArray[np.bool_]]) -> None:
        """Put each link's ``outcomes`` (taken last, in order) back before its next ones."""
        rows = [np.concatenate([back, self._table[n, self._next[n]:self._len[n]]])
                for n, back in enumerate(outcomes)]
        self._len = np.array([len(r) for r in rows], dtype=np.intp)
        self._table = np.zeros((len(rows), int(self._len.max(initial=0))), dtype=bool)
        for n, r in enumerate(rows):
            self._table[n, :len(r)] = r
        self._next[:] = 0

    def _refill(self, need: NDArray[np.intp]) -> None:
        rows = []
        for n, g in enumerate(self.groups):
            row = self._table[n, self._next[n]:self._len[n]]
            while len(row) < need[n]:
                row = np.concatenate([row, draw_losses(g.loss, g.rng, DRAW_AHEAD, 1)[:, 0]])
            rows.append(row)
        self._len = np.array([len(r) for r in rows], dtype=np.intp)
        self._table = np.zeros((len(rows), int(self._len.max())), dtype=bool)
        for n, r in enumerate(rows):
            self._table[n, :len(r)] = r
        self._next[:] = 0


class ChannelBank:
    """n links at once (see the module): masks, hold, latency ring and counts.

    Args:
        links: n >= 1.
        groups: the lossy links' streams (a link in no group never loses a message).
        every: (n,) a message every ``every[n]`` >= 1 points (one int: every link).
        latency: (n,) latency [points] >= 0 (one int: every link).
        first_arrives: the first point's message always arrives, is not counted, and fills
            the ring (uplink, peer links); else it is sent like every other (command link).
        lookahead: points whose masks :meth:`transmit` makes at once (>= 1; the same masks
            as one point at a time while :attr:`active` does not change).

    Raises:
        ValueError: on n < 1, every < 1, latency < 0, a group link out of range or in two
            groups, or a group whose links send at different periods.
    """

    def __init__(self, *, links: int, groups: Sequence[LinkGroup] = (),
                 every: int | Sequence[int] = 1, latency: int | Sequence[int] = 0,
                 first_arrives: bool, lookahead: int = 1) -> None:
        if links < 1:
            raise ValueError(f"'links' must be >= 1 (got {links})")
        self.n = links
        self.every = np.broadcast_to(np.asarray(every, dtype=np.int64), (links,)).copy()
        self.latency = np.broadcast_to(np.asarray(latency, dtype=np.int64), (links,)).copy()
        if (self.every < 1).any() or (self.latency < 0).any():
            raise ValueError(f"a link needs every >= 1 and latency >= 0 (got every "
                             f"{self.every.tolist()}, latency {self.latency.tolist()})")
        seen = [n for g in groups for n in g.links]
        if len(set(seen)) != len(seen) or any(not 0 <= n < links for n in seen):
            raise ValueError(f"every group link must be one of the {links} links, in one group (got {seen})")
        for g in groups:
            if len({int(self.every[n]) for n in g.links}) > 1:
                raise ValueError(f"the links {g.links} of one stream must share 'every'")
        self.first_arrives = first_arrives
        self.lookahead = max(1, lookahead)
        wide = [g for g in groups if len(g.links) > 1]
        self._groups = tuple(_Outcomes(g) for g in wide)
        self._group_links = tuple(np.array(g.links, dtype=np.intp) for g in wide)
        self._singles = _SingleLinks([g for g in groups if len(g.links) == 1])
        self._active = np.ones(links, dtype=bool)
        slots = int(self.latency.max()) + 1
        self.held = np.zeros((links, 3))
        self.ring = np.zeros((slots, links, 3))
        self.received = self.held if slots == 1 else np.zeros((links, 3))  # one array: no latency
        self.first: int | None = None
        # memoised masks of points _base .. _base + len - 1 (not yet counted)
        self._base = 0
        self._sending = np.zeros((0, links), dtype=bool)
        self._lost = np.zeros((0, links), dtype=bool)
        self._arrives = np.zeros((0, links), dtype=np.uint8)
        self.sent, self.lost, self.burst, self.longest = (np.zeros(links, dtype=np.int64) for _ in range(4))
        self.state = ChannelState(0, 0, slots, int(first_arrives), links, None,
                                  self.latency.ctypes.data, self.held.ctypes.data,
                                  self.ring.ctypes.data, self.received.ctypes.data)

    @property
    def active(self) -> NDArray[np.bool_]:
        """(n,) the links that send (read-only; :meth:`set_active` changes it)."""
        view = self._active.view()
        view.flags.writeable = False
        return view

    def set_active(self, active: NDArray[np.bool_]) -> None:
        """From the first point not yet counted on, only the links ``active`` (n,) send.
        Masks already made for later points are unmade: their outcomes go back to their
        streams' queues, in order, so every link's c-th message keeps its outcome (exact
        for links with a stream of their own and for groups whose links were all active;
        a group link that was off gives back "arrived")."""
        active = np.asarray(active, dtype=bool)
        if active.shape != (self.n,):
            raise ValueError(f"'active' must have shape ({self.n},) (got {active.shape})")
        sending, lost = self._sending, self._lost
        for outcomes, cols in zip(self._groups, self._group_links):
            rows = sending[:, cols].any(axis=1)
            outcomes.give_back(lost[rows][:, cols])
        cols = self._singles.links
        if cols.size:
            self._singles.give_back([lost[sending[:, n], n] for n in cols])
        self._sending, self._lost, self._arrives = (a[:0] for a in (sending, lost, self._arrives))
        self._active = active.copy()

    @property
    def next_point(self) -> int:
        """The first point whose messages are not counted yet (0 before the first)."""
        return self._base

    @property
    def slots(self) -> int:
        """The ring's length: max(latency) + 1."""
        return self.ring.shape[0]

    # ------------------------------------------------------------------ masks
    def _schedule(self, k0: int, count: int) -> NDArray[np.bool_]:
        e = np.arange(k0, k0 + count, dtype=np.int64)[:, None] - self.first
        sending = (e % self.every == 0) & self._active
        if self.first_arrives:
            sending &= e > 0
        return sending

    def _draw(self, k0: int, count: int) -> None:
        """Append the masks of points ``k0 .. k0 + count - 1`` (k0: the first not drawn)."""
        sending = self._schedule(k0, count)
        lost = np.zeros_like(sending)
        for outcomes, cols in zip(self._groups, self._group_links):
            s = sending[:, cols]
            rows = np.flatnonzero(s.any(axis=1))
            if rows.size:
                lost[rows[:, None], cols] = outcomes.take(rows.size) & s[rows]
        if self._singles.links.size:
            cols = self._singles.links
            lost[:, cols] = self._singles.take(sending[:, cols])
        arrives = (sending & ~lost).astype(np.uint8)
        if self.first_arrives and k0 == self.first:
            arrives[0] = 1  # the first message always arrives
        self._sending = np.concatenate([self._sending, sending])
        self._lost = np.concatenate([self._lost, lost])
        self._arrives = np.concatenate([self._arrives, arrives])

    def masks(self, k0: int, count: int) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.uint8]]:
        """(sending, lost, arrives), each (count, n), of points ``k0 .. k0 + count - 1``:
        made once per point, in point order (``arrives``: C-contiguous, 1 where the held
        value takes the point's message, the first one included).

        Raises:
            ValueError: ``k0`` is a point already counted, or after a point not yet drawn.
        """
        if self.first is None:
            self.first = self._base = k0
        have = self._base + len(self._sending)
        if not self._base <= k0 <= have:
            raise ValueError(f"the channel's masks of point {k0} are not available (points "
                             f"{self._base} .. {have - 1} are)")
        if k0 + count > have:
            self._draw(have, k0 + count - have)
        rows = slice(k0 - self._base, k0 - self._base + count)
        return self._sending[rows], self._lost[rows], self._arrives[rows]

    def prepare(self, k0: int, count: int) -> None:
        """Before a C call of points ``k0 .. k0 + count - 1``: their masks into :attr:`state`."""
        arrives = self.masks(k0, count)[2]
        self.state.k0, self.state.first = k0, self.first
        self.state.arrives = arrives.ctypes.data  # alive until the masks are counted

    # ------------------------------------------------------------------ counts
    def count(self, k0: int, done: int) -> None:
        """Count the messages of points ``k0 .. k0 + done - 1`` (each point once: points
        already counted are skipped) and forget their masks."""
        start = max(k0, self._base)
        stop = min(k0 + done, self._base + len(self._sending))
        if stop <= start:
            return
        rows = slice(start - self._base, stop - self._base)
        sending, lost = self._sending[rows], self._lost[rows]
        self.sent += sending.sum(axis=0)
        self.lost += lost.sum(axis=0)
        if len(sending) == 1:
            self.burst = np.where(lost[0], self.burst + 1, np.where(sending[0], 0, self.burst))
            np.maximum(self.longest, self.burst, out=self.longest)
        else:
            for n in np.flatnonzero(sending.any(axis=0)):
                self._runs(n, lost[sending[:, n], n])
        cut = stop - self._base
        self._sending, self._lost, self._arrives = (a[cut:] for a in (self._sending, self._lost, self._arrives))
        self._base = stop

    def _runs(self, n: int, lost: NDArray[np.bool_]) -> None:
        """Link ``n``'s burst and longest burst after its messages' outcomes ``lost``."""
        idx = np.arange(len(lost))
        reset = np.maximum.accumulate(np.where(lost, -1, idx))  # the last arrival so far
        run = np.where(lost, np.where(reset < 0, self.burst[n] + idx + 1, idx - reset), 0)
        self.longest[n] = max(int(self.longest[n]), int(run.max()))
        self.burst[n] = int(run[-1])

    def statistics(self, *, sinks: Sequence[str] = (),
                   links: Sequence[tuple[str, str]] = ()) -> LinkStatistics:
        """What the links carried so far (zeros before the first point)."""
        return LinkStatistics(tuple(int(v) for v in self.sent), tuple(int(v) for v in self.lost),
                              tuple(int(v) for v in self.longest), tuple(sinks), tuple(links))

    # ------------------------------------------------------------------ the reference path
    def transmit(self, k: int, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Point ``k`` on the Python path: every link sends its row of ``values`` (n, 3)
        (when its schedule says so), the arrivals are held, counted, and the (n, 3) values
        delivered at ``k`` are returned (:attr:`received`, overwritten at the next point)."""
        if k + 1 > self._base + len(self._sending) and self.first is not None:
            self.masks(k, self.lookahead)
        arrives = self.masks(k, 1)[2][0].astype(bool)
        self.held[arrives] = values[arrives]
        slots = self.slots
        if slots > 1:
            e = k - self.first
            if e == 0 and self.first_arrives:
                self.ring[:] = self.held
            else:
                self.ring[e % slots] = self.held
            self.received[:] = self.ring[(e - self.latency) % slots, np.arange(self.n)]
        self.count(k, 1)
        return self.received
