"""Decentralised mode: every agent computes its own xi_i from per-link messages.

The paper (Section V) remarks that the base station "can be removed if each quadcopter
can ... share [positions] via Bluetooth or Wi-Fi".  Then agent i computes

    xi_i = sum_j a_ij ((y_i - h_i) - (y_j^(i) - h_j)) + sum_k g_ik (y_i - h_i - r_k)
         = sum_j L_f[i, j] z_j^(i) + b_i,   b = L_tau r - L_f h,

from its own position y_i (its own fix or estimate, no link: z_i^(i) = y_i) and the last
message y_j^(i) it received from each neighbour j over the directed link j -> i.  h and r
are known on board (the formation plan and the target's trajectory: see
docs/realism.md).  Each link is a :class:`Channel`: a message every ``every`` steps, lost
by its own loss process drawing from its own seeded generator, delivered ``latency``
steps after it was sent; a lost message leaves i holding the last one received.

The sum over each row of L_f runs in the order of scipy's CSR product (the base
station's ``L_f @ y``), so with ideal links the run is bit-identical to the base-station
run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..master import Signal, XiPoint
from ..results import MetricsContext, StageMetrics
from ._channel import BernoulliLoss, LossProcess

__all__ = ["Channel", "DirectedLinkStatistics", "LinkNetwork"]

_BLOCK = 128  # uniforms drawn at once per Bernoulli link (the same sequence as one by one)


class _BernoulliDraws:
    """The Bernoulli links' losses, vectorised: each link's uniforms come from its own
    generator in blocks of ``_BLOCK`` and are used in order, so link n loses its c-th
    message exactly when the c-th ``rng.random()`` of its generator is < p — what
    :class:`BernoulliLoss` decides one call at a time."""

    def __init__(self, links: NDArray[np.intp], p: NDArray[np.float64],
                 rngs: tuple[np.random.Generator, ...]) -> None:
        self.links, self.p, self.rngs = links, p, rngs
        self._u = np.zeros((len(links), _BLOCK))
        self._next = np.full(len(links), _BLOCK, dtype=np.intp)  # empty: drawn on first use

    def lost(self, sending: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(len(links),) lost among the links sending now (False for the others)."""
        rows = np.flatnonzero(sending[self.links])
        for r in rows[self._next[rows] == _BLOCK]:
            self._u[r] = self.rngs[r].random(_BLOCK)
            self._next[r] = 0
        out = np.zeros(len(self.links), dtype=bool)
        out[rows] = self._u[rows, self._next[rows]] < self.p[rows]
        self._next[rows] += 1
        return out


@dataclass(frozen=True, slots=True, eq=False)
class Channel:
    """One directed link's radio: ``loss`` (None: every message arrives), ``latency``
    [communication steps] >= 0, a message every ``every`` >= 1 steps, and the link's own
    seeded generator ``rng`` (drawn from only when ``loss`` is set)."""

    loss: LossProcess | None
    latency: int
    every: int
    rng: np.random.Generator


@dataclass(frozen=True, slots=True)
class DirectedLinkStatistics:
    """Counts per directed link (``links``: (source, sink) names, in order): messages
    ``sent`` and ``lost`` and the ``longest_burst`` of consecutive lost messages."""

    links: tuple[tuple[str, str], ...]
    sent: tuple[int, ...]
    lost: tuple[int, ...]
    longest_burst: tuple[int, ...]

    def summary(self, agents: Sequence[str]) -> dict[str, object]:
        """``metrics.json``'s ``links`` entry: totals; per link ``"source->sink"``
        ``sent``, ``lost``, ``loss_rate``, ``longest_burst``; and per agent (every one of
        ``agents``) the same over the links it listens to (its incoming messages)."""
        def rate(lost: int, sent: int) -> float:
            return lost / sent if sent else 0.0

        def entry(sent: int, lost: int, burst: int) -> dict[str, object]:
            return {"sent": sent, "lost": lost, "loss_rate": rate(lost, sent), "longest_burst": burst}

        per_agent = {name: [0, 0, 0] for name in agents}
        for (_, sink), s, n, b in zip(self.links, self.sent, self.lost, self.longest_burst):
            acc = per_agent[sink]
            acc[0], acc[1], acc[2] = acc[0] + s, acc[1] + n, max(acc[2], b)
        sent, lost = sum(self.sent), sum(self.lost)
        return {"sent": sent, "lost": lost, "loss_rate": rate(lost, sent),
                "links": {f"{a}->{b}": entry(s, n, lb) for (a, b), s, n, lb in
                          zip(self.links, self.sent, self.lost, self.longest_burst)},
                "agents": {name: entry(*acc) for name, acc in per_agent.items()}}


def _links_of(L: sp.csr_array) -> list[tuple[int, int]]:
    """The directed links (source j, sink i) of the stored off-diagonal entries of L_f,
    in CSR order (row i, then column j)."""
    rows = np.repeat(np.arange(L.shape[0]), np.diff(L.indptr))
    return [(j, i) for i, j in zip(rows.tolist(), L.indices.tolist()) if i != j]


class LinkNetwork:
    """The messages over every directed link j -> i (L_f[i, j] != 0) and each agent's xi.

    Args:
        L_f: (m, m) the formation Laplacian (with pins) the agents use, CSR.
        channels: the radio of every directed link, keyed by (source j, sink i) agent
            indices; every off-diagonal stored entry of ``L_f`` needs one.
        names: the m agent names (for the statistics).

    Raises:
        ValueError: when a link of ``L_f`` has no channel or a channel no link, or on a
            latency < 0 or a period < 1.
    """

    signal = Signal.XI

    def __init__(self, *, L_f: sp.csr_array, channels: Mapping[tuple[int, int], Channel],
                 names: Sequence[str]) -> None:
        pairs = _links_of(sp.csr_array(L_f))
        if set(pairs) != set(channels):
            missing, extra = set(pairs) - set(channels), set(channels) - set(pairs)
            raise ValueError(f"channels must match the links of L_f (missing {sorted(missing)}, "
                             f"not links {sorted(extra)})")
        self._names = tuple(names)
        self._pairs = tuple(pairs)
        self._index = {p: n for n, p in enumerate(pairs)}
        self._channels = tuple(channels[p] for p in pairs)
        for ch in self._channels:
            if ch.latency < 0 or ch.every < 1:
                raise ValueError(f"a channel needs latency >= 0 and every >= 1 (got "
                                 f"{ch.latency}, {ch.every})")
        self._source = np.array([p[0] for p in pairs], dtype=np.intp)
        self._latency = np.array([c.latency for c in self._channels], dtype=np.intp)
        self._every = np.array([c.every for c in self._channels], dtype=np.intp)
        n_links = len(pairs)
        self._ring = np.zeros((int(self._latency.max(initial=0)) + 1, n_links, 3))
        self._held = np.zeros((n_links, 3))
        self._received = np.zeros((n_links, 3))
        self._sent, self._lost, self._burst, self._longest = (
            np.zeros(n_links, dtype=np.int64) for _ in range(4))
        self._first: int | None = None
        bernoulli = np.array([n for n, c in enumerate(self._channels)
                              if isinstance(c.loss, BernoulliLoss)], dtype=np.intp)
        self._bernoulli = _BernoulliDraws(
            bernoulli, np.array([self._channels[n].loss.p for n in bernoulli], dtype=float),
            tuple(self._channels[n].rng for n in bernoulli))
        self.use_graph(L_f)

    def use_graph(self, L_f: sp.csr_array) -> None:
        """From the next point on, combine with ``L_f`` (e.g. a failed agent removed): its
        links must be links of the network; the others are no longer sent (nor counted),
        every link keeps its state and stream.

        Raises:
            ValueError: when ``L_f`` has a link the network has no channel for.
        """
        L = sp.csr_array(L_f)
        m = L.shape[0]
        rows = np.repeat(np.arange(m), np.diff(L.indptr))
        off = rows != L.indices
        unknown = [p for p in _links_of(L) if p not in self._index]
        if unknown:
            raise ValueError(f"L_f has links without a channel: {sorted(unknown)}")
        self._active = np.zeros(len(self._pairs), dtype=bool)
        self._active[[self._index[p] for p in _links_of(L)]] = True
        self._lossy = tuple(n for n, c in enumerate(self._channels)  # other loss models
                            if c.loss is not None and not isinstance(c.loss, BernoulliLoss)
                            and self._active[n])
        # the value of each stored entry: own position (diagonal) or a link's message
        self._data = np.asarray(L.data, dtype=float)[:, None]
        self._own = np.flatnonzero(~off)
        self._own_rows = rows[~off]
        self._link_entries = np.flatnonzero(off)
        self._entry_link = np.array([self._index[p] for p in _links_of(L)], dtype=np.intp)
        lengths = np.diff(L.indptr)
        self._order = tuple((r, L.indptr[r] + q) for q in range(int(lengths.max(initial=0)))
                            for r in [np.flatnonzero(lengths > q)])
        self._z = np.zeros((L.nnz, 3))
        self._acc = np.zeros((m, 3))

    @property
    def links(self) -> tuple[tuple[str, str], ...]:
        """Every directed link as (source, sink) names, in the order of :attr:`received`."""
        return tuple((self._names[j], self._names[i]) for j, i in self._pairs)

    @property
    def received(self) -> NDArray[np.float64]:
        """(n_links, 3) read-only: the position each sink holds from its source at the
        last point [m] (overwritten at the next)."""
        view = self._received.view()
        view.flags.writeable = False
        return view

    def xi(self, point: XiPoint, out: NDArray[np.float64]) -> None:
        """The stage: send, lose and deliver the messages of point ``point.k``, then every
        agent's xi from its own measured position and what its links delivered."""
        self.compute(point.k, point.measured, point.offsets, out=out)

    def compute(self, k: int, own: NDArray[np.float64], offsets: NDArray[np.float64], *,
                out: NDArray[np.float64]) -> None:
        """Send, lose and deliver the messages of point ``k``, then every agent's xi.

        Args:
            k: the communication point (called once per point, in order).
            own: (m, 3) each agent's own position (its fix or estimate) [m].
            offsets: (m, 3) b_k = L_tau r(t_k) - L_f h(t_k) [m].
            out: (m, 3) written with xi [m].
        """
        self._deliver(k, own)
        z = self._z
        z[self._own] = own[self._own_rows]
        z[self._link_entries] = self._received[self._entry_link]
        products = self._data * z
        acc = self._acc
        acc[:] = 0.0
        for rows, entries in self._order:  # each row summed in CSR order, as L_f @ y
            acc[rows] += products[entries]
        np.add(acc, offsets, out=out)

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``links``, and ``packets_lost`` per agent (the messages it missed) and per group."""
        links = self.statistics().summary(context.agents)
        return StageMetrics("links", links, {n: {"packets_lost": a["lost"]}
                                             for n, a in links["agents"].items()})

    def _deliver(self, k: int, own: NDArray[np.float64]) -> None:
        if self._first is None:  # the message at the first point always arrives
            self._first = k
            self._held[:] = own[self._source]
            self._ring[:] = self._held
            self._received[:] = self._held
            return
        elapsed = k - self._first
        sending = (elapsed % self._every == 0) & self._active
        arrived = sending.copy()
        arrived[self._bernoulli.links] &= ~self._bernoulli.lost(sending)
        for i in self._lossy:
            if sending[i]:
                ch = self._channels[i]
                arrived[i] = not bool(ch.loss.lost(ch.rng, 1)[0])
        lost = sending & ~arrived
        self._held[arrived] = own[self._source[arrived]]
        self._sent += sending
        self._lost += lost
        self._burst = np.where(lost, self._burst + 1, np.where(sending, 0, self._burst))
        np.maximum(self._longest, self._burst, out=self._longest)
        size = self._ring.shape[0]
        self._ring[elapsed % size] = self._held
        self._received[:] = self._ring[(elapsed - self._latency) % size, np.arange(len(self._pairs))]

    def statistics(self) -> DirectedLinkStatistics:
        """What the links carried so far (zeros before the first point)."""
        return DirectedLinkStatistics(self.links, tuple(int(v) for v in self._sent),
                                      tuple(int(v) for v in self._lost),
                                      tuple(int(v) for v in self._longest))
