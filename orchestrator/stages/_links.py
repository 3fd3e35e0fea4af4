"""Decentralised mode: every agent computes its own xi_i from per-link messages.

The paper (Section V) remarks that the base station "can be removed if each quadcopter
can ... share [positions] via Bluetooth or Wi-Fi".  Then agent i computes

    xi_i = sum_j a_ij ((y_i - h_i) - (y_j^(i) - h_j)) + sum_k g_ik (y_i - h_i - r_k)
         = sum_j L_f[i, j] z_j^(i) + b_i,   b = L_tau r - L_f h,

from its own position y_i (its own fix or estimate, no link: z_i^(i) = y_i) and the last
message y_j^(i) it received from each neighbour j over the directed link j -> i.  h and r
are known on board (the formation plan and the target's trajectory: see
docs/realism.md).  Each link is a :class:`~._channel.Channel` (its settings) and one link
of the network's :class:`~._channel.ChannelBank`: a message every ``every`` steps, lost
by its own loss process drawing from its own seeded generator, delivered ``latency``
steps after it was sent; a lost message leaves i holding the last one received.  The C
kernel (``c/stage_links.c``) makes agent i's links and ξ_i with the same masks and the
same arithmetic.

The sum over each row of L_f runs in the order of scipy's CSR product (the base
station's ``L_f @ y``), so with ideal links the run is bit-identical to the base-station
run.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ..master import NativeContext, NativeKernel, Signal, XiPoint
from ..results import MetricsContext, StageMetrics
from ._channel import Channel, ChannelBank, ChannelState, LinkGroup, LinkStatistics

__all__ = ["Channel", "DirectedLinkStatistics", "LinkNetwork"]

DirectedLinkStatistics = LinkStatistics  # the one statistics type (the old name kept)


class _LinksState(ctypes.Structure):  # nsw_links_state in c/stage_links.c
    _fields_ = [("channel", ChannelState), ("in_ptr", ctypes.c_void_p), ("in_links", ctypes.c_void_p),
                ("source", ctypes.c_void_p), ("indptr", ctypes.c_void_p), ("entry_link", ctypes.c_void_p),
                ("data", ctypes.c_void_p)]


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
        L = sp.csr_array(L_f)
        pairs = _links_of(L)
        if set(pairs) != set(channels):
            missing, extra = set(pairs) - set(channels), set(channels) - set(pairs)
            raise ValueError(f"channels must match the links of L_f (missing {sorted(missing)}, "
                             f"not links {sorted(extra)})")
        self._names = tuple(names)
        self._pairs = tuple(pairs)
        self._index = {p: n for n, p in enumerate(pairs)}
        chans = tuple(channels[p] for p in pairs)
        for ch in chans:
            if ch.latency < 0 or ch.every < 1:
                raise ValueError(f"a channel needs latency >= 0 and every >= 1 (got "
                                 f"{ch.latency}, {ch.every})")
        self._bank = ChannelBank(
            links=max(len(pairs), 1), first_arrives=True, lookahead=64,
            groups=[LinkGroup((n,), c.loss, c.rng) for n, c in enumerate(chans) if c.loss is not None],
            every=[c.every for c in chans] or 1, latency=[c.latency for c in chans] or 0)
        m = L.shape[0]
        self._source = np.array([p[0] for p in pairs] or [0], dtype=np.int64)
        sinks = np.array([p[1] for p in pairs], dtype=np.int64)
        # the links of each sink (CSR order within a row), for the C kernel's row i
        self._in_links = np.argsort(sinks, kind="stable").astype(np.int64)
        self._in_ptr = np.searchsorted(sinks[self._in_links], np.arange(m + 1)).astype(np.int64)
        self._state: _LinksState | None = None
        self.use_graph(L)

    def use_graph(self, L_f: sp.csr_array) -> None:
        """From the next point on, combine with ``L_f`` (e.g. a failed agent removed): its
        links must be links of the network; the others are no longer sent (nor counted),
        every link keeps its state and stream (its c-th message, its c-th outcome).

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
        active = np.zeros(self._bank.n, dtype=bool)
        active[[self._index[p] for p in _links_of(L)]] = True
        self._bank.set_active(active if self._pairs else np.zeros(1, dtype=bool))
        # the value of each stored entry: own position (diagonal) or a link's message
        self._data = np.ascontiguousarray(L.data, dtype=np.float64)
        self._indptr = np.ascontiguousarray(L.indptr, dtype=np.int64)
        self._entry_link = np.full(L.nnz, -1, dtype=np.int64)
        self._entry_link[off] = [self._index[p] for p in _links_of(L)]
        self._own = np.flatnonzero(~off)
        self._own_rows = rows[~off]
        self._link_entries = np.flatnonzero(off)
        self._entry_links = self._entry_link[off]
        lengths = np.diff(L.indptr)
        self._order = tuple((r, L.indptr[r] + q) for q in range(int(lengths.max(initial=0)))
                            for r in [np.flatnonzero(lengths > q)])
        self._z = np.zeros((L.nnz, 3))
        self._acc = np.zeros((m, 3))
        if self._state is not None:
            self._point_state()

    @property
    def links(self) -> tuple[tuple[str, str], ...]:
        """Every directed link as (source, sink) names, in the order of :attr:`received`."""
        return tuple((self._names[j], self._names[i]) for j, i in self._pairs)

    @property
    def received(self) -> NDArray[np.float64]:
        """(n_links, 3) read-only: the position each sink holds from its source at the
        last point [m] (overwritten at the next)."""
        view = self._bank.received[:len(self._pairs)].view()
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
        received = self._bank.transmit(k, own[self._source])
        z = self._z
        z[self._own] = own[self._own_rows]
        z[self._link_entries] = received[self._entry_links]
        products = self._data[:, None] * z
        acc = self._acc
        acc[:] = 0.0
        for rows, entries in self._order:  # each row summed in CSR order, as L_f @ y
            acc[rows] += products[entries]
        np.add(acc, offsets, out=out)

    def native(self, context: NativeContext) -> NativeKernel | None:
        """Every agent's links and ξ as a C kernel (None for a subclass)."""
        fn = context.kernel("nsw_stage_links")
        if type(self) is not LinkNetwork or fn is None:
            return None
        self._state = _LinksState()
        self._point_state()
        bank = self._bank
        return NativeKernel(fn, ctypes.addressof(self._state), prepare=self._prepare,
                            finish=bank.count, keep=(self,))

    def _point_state(self) -> None:
        s, bank = self._state, self._bank
        s.channel = bank.state
        s.in_ptr, s.in_links = self._in_ptr.ctypes.data, self._in_links.ctypes.data
        s.source, s.indptr = self._source.ctypes.data, self._indptr.ctypes.data
        s.entry_link, s.data = self._entry_link.ctypes.data, self._data.ctypes.data

    def _prepare(self, k0: int, count: int) -> None:
        self._bank.prepare(k0, count)
        self._state.channel = self._bank.state  # a copy of the bank's fields for this call

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``links``, and ``packets_lost`` per agent (the messages it missed) and per group."""
        links = self.statistics().summary(context.agents)
        return StageMetrics("links", links, {n: {"packets_lost": a["lost"]}
                                             for n, a in links["agents"].items()})

    def statistics(self) -> LinkStatistics:
        """What the links carried so far (zeros before the first point)."""
        n = len(self._pairs)
        s = self._bank.statistics(sinks=[b for _, b in self.links], links=self.links)
        return LinkStatistics(s.sent[:n], s.lost[:n], s.longest_burst[:n], s.sinks, s.links)
