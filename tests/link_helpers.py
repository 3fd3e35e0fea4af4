"""Shared helpers for the radio tests (uplink, command link, peer links): walking a link's
delivered values point by point against the messages it was sent."""

from __future__ import annotations

import numpy as np


def hold_runs(delivered: np.ndarray, fresh: np.ndarray, *, initial: np.ndarray | None = None,
              start: int = 1, unambiguous: bool = False, atol: float = 1e-12) -> tuple[int, int]:
    """Walk one link from point ``start`` on: at each point the link either delivered its
    fresh message (``fresh[k]``) or held exactly the value it delivered before
    (``delivered[k - 1]``; ``initial`` before point 0).  Asserts that, and returns
    (points held, the longest run of consecutive holds).

    Args:
        delivered, fresh: (n, 3) what the receiver used and what was sent for it.
        unambiguous: also assert that a fresh value differs from the held one (so the two
            cases cannot be confused).
    """
    held = burst = longest = 0
    for k in range(start, delivered.shape[0]):
        before = delivered[k - 1] if k else (np.zeros(3) if initial is None else initial)
        if np.allclose(delivered[k], fresh[k], rtol=0, atol=atol):
            burst = 0
            if unambiguous:
                assert not np.allclose(before, fresh[k], rtol=0, atol=atol), k
        else:  # lost: exactly the previous value is held
            np.testing.assert_allclose(delivered[k], before, rtol=0, atol=atol)
            held, burst = held + 1, burst + 1
            longest = max(longest, burst)
    return held, longest
