"""The chunked b_k = L_tau r_k - L_f h_k equals the per-point products bit for bit."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from niswarm.orchestrator.master._execution import _graph_offsets  # internal: its own test


def test_chunked_offsets_equal_per_point_products() -> None:
    rng = np.random.default_rng(7)
    m, tau, n = 37, 3, 50
    L_f = sp.csr_array(sp.random(m, m, density=0.2, random_state=1) * 3.7 + sp.eye(m) * 2.1)
    L_tau = sp.csr_array(-sp.random(m, tau, density=0.5, random_state=2))
    h = rng.normal(size=(n, m, 3)) * 10.0 ** rng.integers(-8, 8, size=(n, m, 3))
    r = rng.normal(size=(n, tau, 3)) * 1e3
    b = _graph_offsets(L_f, L_tau, h, r)
    ref = np.stack([L_tau @ r[k] - L_f @ h[k] for k in range(n)])
    assert b.flags.c_contiguous and b.shape == (n, m, 3)
    assert np.array_equal(b, ref)  # bit for bit
