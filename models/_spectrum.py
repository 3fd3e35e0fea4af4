"""The eigenvalues of one group's ``L_ii`` (symmetric: Assumption 1's graph inside a group is
undirected), which Assumption 1 (the smallest) and the certificate (every mode) read.

Up to :data:`DENSE_EIGEN_MAX_AGENTS` agents in the group: LAPACK's dense ``eigvalsh`` of the
block, the arithmetic every earlier result was computed with (bit for bit).  Above it the
dense route is cubic in the group's size (a 10,000-agent ring: minutes of CPU and 800 MB),
so the block is reordered by reverse Cuthill–McKee (a permutation: the same eigenvalues) to a
band of half-width ``b`` and LAPACK's banded solver (``scipy.linalg.eigvals_banded``) takes
it: ``O(n^2 b)`` time and ``O(n b)`` memory (a ring: ``b = 2``, 0.9 s at 10,000 agents).  The
two agree to 1e-12 of the block's largest eigenvalue (``tests/test_internals_sparse_graph.py``:
a 2049-agent ring, and random graphs and a ring with the threshold lowered; measured 4.6e-15 to
7.1e-15 on rings of 2049 to 4096 agents), not bit for bit; a tiny smallest eigenvalue (1e-7
for a 10,000-ring) is thus known to ~1e-8 relative on either route.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.linalg import eigvals_banded
from scipy.sparse.csgraph import reverse_cuthill_mckee

from ._formation import DENSE_SOLVE_MAX_AGENTS

__all__ = ["DENSE_EIGEN_MAX_AGENTS", "group_eigenvalues"]

FloatArray = NDArray[np.float64]

DENSE_EIGEN_MAX_AGENTS = DENSE_SOLVE_MAX_AGENTS
"""Groups up to this many agents take the dense ``eigvalsh`` (the threshold of ``eta``'s dense
solve, :data:`niswarm.models._formation.DENSE_SOLVE_MAX_AGENTS`), larger ones the banded one."""


def group_eigenvalues(block: sp.sparray) -> FloatArray:
    """The eigenvalues of the symmetric sparse ``block`` (its lower triangle read, as
    ``numpy.linalg.eigvalsh`` does), ascending; dense up to :data:`DENSE_EIGEN_MAX_AGENTS`
    rows, else :func:`banded_eigenvalues`."""
    if block.shape[0] <= DENSE_EIGEN_MAX_AGENTS:
        return np.linalg.eigvalsh(block.toarray())
    return banded_eigenvalues(block)


def banded_eigenvalues(block: sp.sparray) -> FloatArray:
    """The eigenvalues of the symmetric sparse ``block`` (lower triangle), ascending: reverse
    Cuthill–McKee, then LAPACK's symmetric band solver on the permuted lower band."""
    n = block.shape[0]
    if n == 0:
        return np.zeros(0)
    lower = sp.tril(sp.csr_array(block, dtype=float)).tocsr()
    pattern = (lower + lower.T).tocsr()
    perm = reverse_cuthill_mckee(pattern, symmetric_mode=True)
    inverse = np.empty(n, dtype=np.intp)
    inverse[perm] = np.arange(n)
    coo = lower.tocoo()
    rows, cols = inverse[coo.row], inverse[coo.col]
    rows, cols = np.maximum(rows, cols), np.minimum(rows, cols)  # the permuted lower triangle
    width = int(np.max(rows - cols, initial=0))
    band = np.zeros((width + 1, n))
    np.add.at(band, (rows - cols, cols), coo.data)  # duplicates summed, as tocsr() does
    return eigvals_banded(band, lower=True)
