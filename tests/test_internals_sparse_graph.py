"""The graph checks are sparse (issue 22: set-up was quadratic to cubic in the agents);
their answers must equal the dense computations they replaced, on small random graphs.

References written here the dense way the library did before: Assumptions 1 and 3 from
the dense ``L_f`` and its ``np.ix_`` blocks (the results must be *equal*, messages and
values included), the singularity verdict from ``np.linalg.cond`` > 1e12 (the same verdict
on every graph drawn: connected and pinned, unpinned, disconnected), ``eta`` from the dense
solve (bit for bit up to ``DENSE_SOLVE_MAX_AGENTS`` agents; the sparse solve above it equal
to 1e-12), each group's eigenvalues from the dense eigvalsh (bit for bit up to the same
threshold; the banded route above it within 1e-12 of the largest eigenvalue).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from niswarm.models import (
    DirectedEdge,
    Pin,
    SingularLaplacianError,
    Topology,
    TransferFunction,
    UndirectedEdge,
    _formation,
    _spectrum,
    certificate,
    check_assumptions,
    diagonal_blocks,
    formation_weights,
    group_indices,
    laplacians,
)
from niswarm.orchestrator import load_scenario
from niswarm.orchestrator.scenario import _theory, stability_problems

_SEEDS = range(40)
_ROOT = Path(__file__).resolve().parents[1]


def _random_topology(rng: np.random.Generator) -> Topology:
    """2-5 groups of 1-6 agents: random edges inside (some groups disconnected), pins (some
    groups unpinned), directed edges between groups with cancelling and non-cancelling rows."""
    sizes = rng.integers(1, 7, size=rng.integers(2, 6))
    groups, agents = [], []
    for g, size in enumerate(sizes):
        members = tuple(f"a{g}_{i}" for i in range(size))
        groups.append(members)
        agents += members
    undirected = []
    for members in groups:
        for i in range(len(members)):
            for j in range(i + 1, len(members)):
                if rng.random() < 0.55:
                    undirected.append(UndirectedEdge(members[i], members[j], float(rng.uniform(0.2, 3.0))))
    targets = ("T1", "T2")
    pins = [Pin(str(rng.choice(targets)), a, float(rng.uniform(0.5, 2.0)))
            for members in groups if rng.random() < 0.8
            for a in members if rng.random() < 0.5]
    directed, seen = [], set()
    for gi in range(1, len(groups)):  # from earlier groups only: Assumption 2 holds
        for sink in groups[gi]:
            if rng.random() < 0.5:
                sources = [a for members in groups[:gi] for a in members]
                picks = rng.choice(len(sources), size=min(2, len(sources)), replace=False)
                w = float(rng.uniform(0.5, 1.5))
                cancel = rng.random() < 0.6 and len(picks) == 2
                for k, p in enumerate(picks):
                    if (sources[p], sink) not in seen:
                        seen.add((sources[p], sink))
                        directed.append(DirectedEdge(sources[p], sink, w if k == 0 or not cancel else -w))
    return Topology(tuple(agents), tuple(groups), tuple(f"G{g}" for g in range(len(groups))), targets,
                    tuple(undirected), tuple(directed), tuple(pins))


def _dense_assumption1_and_3(topology: Topology) -> list[tuple[bool, str, float | None]]:
    """Assumption 1's smallest eigenvalues and Assumption 3's row sums, the dense way."""
    L_f = laplacians(topology).L_f.toarray()
    scale = max(1.0, float(np.max(np.abs(L_f))))
    out = []
    groups = group_indices(topology)
    for ix in groups:
        lam = float(np.linalg.eigvalsh(L_f[np.ix_(ix, ix)])[0])
        out.append((lam > 1e-12 * scale, "lam_min", lam))
    for i, ix in enumerate(groups):
        for j, jx in enumerate(groups):
            block = L_f[np.ix_(ix, jx)]
            if i == j or not np.any(block):
                continue
            sums = block.sum(axis=1)
            bad = [(topology.groups[i][r], float(sums[r])) for r in range(ix.size)
                   if abs(sums[r]) > 1e-12 * scale]
            out += [(False, agent, total) for agent, total in bad] or [(True, f"G{j}->G{i}", None)]
    return out


@pytest.mark.parametrize("seed", _SEEDS)
def test_assumptions_equal_the_dense_reference(seed: int) -> None:
    topology = _random_topology(np.random.default_rng(seed))
    report = check_assumptions(topology)
    a1 = [r for r in report.results if r.assumption.value == 1]
    a3 = [r for r in report.results if r.assumption.value == 3 and r.subject]
    got = [("L_ii is not positive definite" not in r.message, "lam_min", r.value) for r in a1]
    got += [(r.ok, r.subject, r.value) for r in a3]
    assert got == _dense_assumption1_and_3(topology)  # exactly: same bits
    L_f = laplacians(topology).L_f.toarray()
    for eig, ix in zip(report.group_eigenvalues, group_indices(topology)):
        assert np.array_equal(eig, np.linalg.eigvalsh(L_f[np.ix_(ix, ix)]))
    for block, ix in zip(diagonal_blocks(topology), group_indices(topology)):
        assert np.array_equal(block, L_f[np.ix_(ix, ix)])


@pytest.mark.parametrize("seed", _SEEDS)
def test_singular_verdict_and_eta_equal_the_dense_reference(seed: int, monkeypatch) -> None:
    topology = _random_topology(np.random.default_rng(seed))
    lap = laplacians(topology)
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    singular = not np.linalg.cond(L_f) <= 1e12
    if singular:
        with pytest.raises(SingularLaplacianError):
            formation_weights(topology)
        return
    dense = -np.linalg.solve(L_f, L_tau)
    assert np.array_equal(formation_weights(topology), dense)  # below the threshold: same bits
    monkeypatch.setattr(_formation, "DENSE_SOLVE_MAX_AGENTS", 0)  # the sparse solve
    np.testing.assert_allclose(formation_weights(topology), dense, rtol=0, atol=1e-12)


def test_the_draws_cover_both_verdicts() -> None:
    """The random graphs include singular and regular L_f and failing Assumption 3 rows."""
    verdicts, bad_rows = set(), 0
    for seed in _SEEDS:
        topology = _random_topology(np.random.default_rng(seed))
        verdicts.add(bool(np.linalg.cond(laplacians(topology).L_f.toarray()) > 1e12))
        bad_rows += sum(1 for r in check_assumptions(topology).results
                        if r.assumption.value == 3 and not r.ok)
    assert verdicts == {True, False} and bad_rows > 0


def test_condition_estimate_is_within_the_dimension_of_the_2_norm_one() -> None:
    """The 1-norm estimate against numpy's exact 2-norm condition number on regular L_f:
    cond_1 / m <= cond_2 <= m cond_1 for m x m matrices (norm equivalence), and the
    estimate is a lower bound of cond_1 — checked here on the draws' regular graphs."""
    for seed in _SEEDS:
        topology = _random_topology(np.random.default_rng(seed))
        L = laplacians(topology).L_f
        A = L.toarray()
        cond2 = np.linalg.cond(A)
        if cond2 > 1e12:
            continue
        est = _formation._condition(L)[0]
        exact1 = np.linalg.cond(A, 1)
        m = A.shape[0]
        assert est <= exact1 * (1 + 1e-12)
        assert exact1 / m <= cond2 * (1 + 1e-12) and cond2 <= m * exact1 * (1 + 1e-12)
        assert est >= exact1 / m  # never far below: a singular L_f cannot hide


def _ring(n: int, rng: np.random.Generator | None = None) -> Topology:
    """One group of ``n`` agents on a ring (weights 1, or drawn from ``rng`` with the agents
    in a random order around it), the first agent pinned."""
    agents = tuple(f"a{i}" for i in range(n))
    order = list(agents) if rng is None else [agents[k] for k in rng.permutation(n)]
    weights = np.ones(n) if rng is None else rng.uniform(0.5, 2.0, size=n)
    edges = tuple(UndirectedEdge(order[i], order[(i + 1) % n], float(w)) for i, w in enumerate(weights))
    return Topology(agents, (agents,), ("A",), ("T1",), edges, (), (Pin("T1", agents[0], 1.0),))


def _dense_eigenvalues(topology: Topology) -> list[np.ndarray]:
    L_f = laplacians(topology).L_f.toarray()
    return [np.linalg.eigvalsh(L_f[np.ix_(ix, ix)]) for ix in group_indices(topology)]


def _assert_within_1e12_of_the_largest(got: np.ndarray, dense: np.ndarray) -> None:
    """The banded route's promise (models/_spectrum.py): every eigenvalue within 1e-12 of the
    largest one's magnitude (the block's 2-norm) of LAPACK's dense eigvalsh."""
    scale = max(1.0, float(np.max(np.abs(dense), initial=0.0)))
    assert got.shape == dense.shape
    np.testing.assert_allclose(got, dense, rtol=0, atol=1e-12 * scale)


def test_group_eigenvalues_switch_to_banded_above_the_threshold(monkeypatch) -> None:
    """At the threshold the dense eigvalsh (same bits), one agent above it the banded route
    (same bits as ``banded_eigenvalues``, within 1e-12 of the dense ones)."""
    monkeypatch.setattr(_spectrum, "DENSE_EIGEN_MAX_AGENTS", 40)
    at, above = _ring(40), _ring(41)
    assert np.array_equal(check_assumptions(at).group_eigenvalues[0], _dense_eigenvalues(at)[0])
    got = check_assumptions(above).group_eigenvalues[0]
    block = laplacians(above).L_f
    assert np.array_equal(got, _spectrum.banded_eigenvalues(block))
    _assert_within_1e12_of_the_largest(got, _dense_eigenvalues(above)[0])


def test_ring_above_the_default_threshold_is_banded_and_equals_the_dense_eigenvalues() -> None:
    """A 2049-agent ring (one above DENSE_EIGEN_MAX_AGENTS = 2048, the threshold of eta's
    dense solve), weights random and agents shuffled around it: reverse Cuthill–McKee
    brings it to half-bandwidth 2 whatever the order, and every eigenvalue (the smallest,
    Assumption 1's, too) is within 1e-12 of the largest of the dense eigvalsh's."""
    assert _spectrum.DENSE_EIGEN_MAX_AGENTS == _formation.DENSE_SOLVE_MAX_AGENTS == 2048
    topology = _ring(2049, np.random.default_rng(7))
    report = check_assumptions(topology)
    dense = _dense_eigenvalues(topology)[0]
    _assert_within_1e12_of_the_largest(report.group_eigenvalues[0], dense)
    assert report.results[0].ok and 0 < report.results[0].value
    np.testing.assert_allclose(report.results[0].value, dense[0], rtol=1e-6)  # ~1e-6: tiny λ_min
    L = laplacians(topology).L_f
    perm = _spectrum.reverse_cuthill_mckee(sp.csr_array(L), symmetric_mode=True)
    coo = sp.csr_array(L)[perm][:, perm].tocoo()
    assert int(np.max(np.abs(coo.row - coo.col))) == 2


@pytest.mark.parametrize("seed", _SEEDS)
def test_banded_route_on_random_graphs_equals_the_dense_one(seed: int, monkeypatch) -> None:
    """Every group banded (threshold 0): disconnected and unpinned groups (zero eigenvalues)
    too, the eigenvalues within 1e-12 and Assumption 1's verdicts the same."""
    topology = _random_topology(np.random.default_rng(seed))
    dense_report = check_assumptions(topology)
    monkeypatch.setattr(_spectrum, "DENSE_EIGEN_MAX_AGENTS", 0)
    report = check_assumptions(topology)
    for got, dense in zip(report.group_eigenvalues, _dense_eigenvalues(topology)):
        _assert_within_1e12_of_the_largest(got, dense)
    assert [r.ok for r in report.results] == [r.ok for r in dense_report.results]


def test_certificate_of_a_banded_group_equals_the_dense_one(monkeypatch) -> None:
    """The certificate reads the report's eigenvalues: with the 41-agent ring's banded, every
    mode's eigenvalue and sampled spectral radius within 1e-12 of the dense route's."""
    kwargs = {"controller": TransferFunction([-1.0, -1.0], [1.0, 10.0]), "sigma": 20.0,
              "topology": _ring(41), "step": 0.01, "figures": False}
    dense = certificate(**kwargs)
    monkeypatch.setattr(_spectrum, "DENSE_EIGEN_MAX_AGENTS", 40)
    banded = certificate(**kwargs)
    assert banded.ok == dense.ok
    (g_dense,), (g_banded,) = dense.groups, banded.groups
    assert len(g_banded.modes) == len(g_dense.modes) == 41
    for a, b in zip(g_banded.modes, g_dense.modes):
        assert abs(a.eigenvalue - b.eigenvalue) <= 1e-12 * 5 and abs(a.spectral_radius - b.spectral_radius) <= 1e-12


@pytest.mark.parametrize(("name", "step", "sigma"), [("exp1", 0.01, 400.0), ("exp1", 0.2, 20.0),
                                                      ("exp2", 0.2, 20.0), ("exp2", 0.01, 400.0)])
def test_failures_above_the_threshold_read_the_groups_eigenvalues(name: str, step: float, sigma: float,
                                                                  monkeypatch) -> None:
    """An unstable scenario's located problems (the largest stable step, the pole, the
    radius, to 6 digits) from each L_ii's eigenvalues, as above 2048 agents, equal those from
    the dense eigvals of the whole L_f (exp2: two groups, L_f block triangular)."""
    sc = load_scenario(_ROOT / "scenarios" / f"{name}.toml").scenario
    bad = sc.model_copy(update={"controller": sc.controller.model_copy(update={"sigma": sigma}),
                                "simulation": sc.simulation.model_copy(update={"communication_step": step})})
    dense = stability_problems(bad)
    monkeypatch.setattr(_theory, "_DENSE_EIGVALS_MAX_AGENTS", 0)
    assert dense and stability_problems(bad) == dense
