"""Graph algebra: Laplacians, Assumptions 1-3 and Lemma 3 on the paper's experiments."""

from __future__ import annotations

import numpy as np
import pytest
from theory_cases import ring_topology, two_group_topology

from niswarm.models import (
    Assumption,
    DirectedEdge,
    Pin,
    SingularLaplacianError,
    Topology,
    TopologyError,
    UndirectedEdge,
    check_assumptions,
    check_formation_weights,
    diagonal_blocks,
    formation_weights,
    laplacians,
)

SQRT17 = np.sqrt(17.0)
EXACT = 1e-12  # eigenvalues of small symmetric matrices: round-off only


def test_exp1_laplacian_eigenvalues() -> None:
    # Ring Laplacian + diag(1, 0, 1, 0): eigenvalues (5 -+ sqrt 17)/2, 2, 3 by hand
    # (= 0.438447, 4.561553 of issue 2).
    L_f = laplacians(ring_topology()).L_f.toarray()
    np.testing.assert_allclose(np.linalg.eigvalsh(L_f),
                               [(5 - SQRT17) / 2, 2, 3, (5 + SQRT17) / 2], atol=EXACT)
    np.testing.assert_allclose(np.linalg.eigvalsh(L_f), [0.438447, 2, 3, 4.561553], atol=5e-7)


def test_exp1_every_agent_tracks_the_target() -> None:
    np.testing.assert_allclose(formation_weights(ring_topology()), np.ones((4, 1)), atol=EXACT)


def test_exp2_block_eigenvalues() -> None:
    L11, L22 = diagonal_blocks(two_group_topology())
    np.testing.assert_allclose(np.linalg.eigvalsh(L11), [(5 - SQRT17) / 2, 3, (5 + SQRT17) / 2],
                               atol=EXACT)
    np.testing.assert_allclose(np.linalg.eigvalsh(L22), [2 - np.sqrt(2), 2 + np.sqrt(2), 4],
                               atol=EXACT)
    np.testing.assert_allclose(np.linalg.eigvalsh(L22), [0.585786, 3.414214, 4], atol=5e-7)


def test_exp2_formation_weights() -> None:
    eta = formation_weights(two_group_topology())
    expected = np.array([[0.5, 0.5, 0.0]] * 3 + [[0.0, 0.0, 1.0]] * 3)
    np.testing.assert_allclose(eta, expected, atol=EXACT)
    checks = check_formation_weights(two_group_topology())
    assert [c.group for c in checks] == ["A", "B"]
    assert all(c.rows_agree and c.matches_closed_form for c in checks)
    np.testing.assert_allclose(checks[0].closed_form, [0.5, 0.5, 0.0], atol=EXACT)


def test_exp2_laplacian_entries() -> None:
    lap = laplacians(two_group_topology())
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    # cf6 (row 5) listens to cf1 with +1 and cf2 with -1: L = D - A entries -1, +1,
    # signed weights cancel in its degree: 2 (triangle) + 0.
    np.testing.assert_array_equal(L_f[5, :3], [-1.0, 1.0, 0.0])
    assert L_f[5, 5] == 2.0
    np.testing.assert_array_equal(L_f[:3, 3:], np.zeros((3, 3)))  # block lower triangular
    np.testing.assert_array_equal(L_tau, [[-1, -1, 0], [0, 0, 0], [0, 0, 0],
                                          [0, 0, -1], [0, 0, -1], [0, 0, 0]])
    assert lap.L_f.shape == (6, 6) and lap.L_tau.shape == (6, 3)


def test_xi_matches_control_law_sum() -> None:
    # xi_i = sum_j a_ij ((y_i-h_i) - (y_j-h_j)) + sum_k a_ik (y_i - h_i - r_k), eq. (3).
    topo = two_group_topology()
    rng = np.random.default_rng(7)
    y, h, r = rng.normal(size=(6, 3)), rng.normal(size=(6, 3)), rng.normal(size=(3, 3))
    idx, tidx = topo.agent_index(), topo.target_index()
    z = y - h
    xi = np.zeros((6, 3))
    for e in topo.undirected:
        i, j = idx[e.a], idx[e.b]
        xi[i] += e.weight * (z[i] - z[j])
        xi[j] += e.weight * (z[j] - z[i])
    for e in topo.directed:
        i, j = idx[e.sink], idx[e.source]
        xi[i] += e.weight * (z[i] - z[j])
    for p in topo.pins:
        xi[idx[p.agent]] += p.gain * (z[idx[p.agent]] - r[tidx[p.target]])
    lap = laplacians(topo)
    np.testing.assert_allclose(lap.L_f @ z + lap.L_tau @ r, xi, atol=1e-13)


def test_assumptions_hold_for_both_experiments() -> None:
    for topo, order in ((ring_topology(), ("G",)), (two_group_topology(), ("A", "B"))):
        report = check_assumptions(topo)
        assert report.ok, [r.message for r in report.results if not r.ok]
        assert report.group_order == order
        assert len(report.of(Assumption.CONNECTED_AND_PINNED)) == len(order)


def test_group_without_pin_fails_assumption_1() -> None:
    base = two_group_topology()
    topo = Topology(base.agents, base.groups, base.group_names, base.targets, base.undirected,
                    base.directed, tuple(p for p in base.pins if p.target != "T3"))
    report = check_assumptions(topo)
    bad = [r for r in report.results if not r.ok]
    assert [(r.assumption, r.subject) for r in bad] == [(Assumption.CONNECTED_AND_PINNED, "B")]
    assert "no agent is pinned" in bad[0].message and "'B'" in bad[0].message
    with pytest.raises(SingularLaplacianError):
        formation_weights(topo)


def test_disconnected_group_fails_assumption_1() -> None:
    base = ring_topology()
    edges = (UndirectedEdge("cf1", "cf2", 1.0), UndirectedEdge("cf3", "cf4", 1.0))
    topo = Topology(base.agents, base.groups, base.group_names, base.targets, edges, (),
                    base.pins)
    bad = [r for r in check_assumptions(topo).results if not r.ok]
    assert len(bad) == 1 and "not connected" in bad[0].message and "2 parts" in bad[0].message


def test_group_cycle_fails_assumption_2() -> None:
    links = (DirectedEdge("cf1", "cf6", 1.0), DirectedEdge("cf2", "cf6", -1.0),
             DirectedEdge("cf4", "cf3", 1.0), DirectedEdge("cf5", "cf3", -1.0))
    report = check_assumptions(two_group_topology(directed=links))
    bad = [r for r in report.results if not r.ok]
    assert [r.assumption for r in bad] == [Assumption.NO_GROUP_CYCLE]
    assert report.group_order is None and "cycle" in bad[0].message


def test_nonzero_row_sum_fails_assumption_3() -> None:
    # cf6 listens to cf1 only: its row of L_BA is [-1, 0, 0], sum -1.
    report = check_assumptions(two_group_topology(directed=(DirectedEdge("cf1", "cf6", 1.0),)))
    bad = [r for r in report.results if not r.ok]
    assert [(r.assumption, r.subject) for r in bad] == [(Assumption.ZERO_ROW_SUMS, "cf6")]
    assert bad[0].value == pytest.approx(-1.0, abs=1e-15)
    assert "'cf6'" in bad[0].message


def test_non_rank_one_pinning_is_flagged() -> None:
    # Theory notes: triangle, agent 1 <- T1, agent 2 <- T2.  L = [[3,-1,-1],[-1,3,-1],
    # [-1,-1,2]] and eta = first two columns of L^-1 = [[5,3],[3,5],[4,4]]/8.
    tri = tuple(UndirectedEdge(a, b, 1.0) for a, b in (("a1", "a2"), ("a2", "a3"), ("a3", "a1")))
    topo = Topology(("a1", "a2", "a3"), (("a1", "a2", "a3"),), ("G",), ("T1", "T2"), tri, (),
                    (Pin("T1", "a1", 1.0), Pin("T2", "a2", 1.0)))
    np.testing.assert_allclose(formation_weights(topo),
                               [[0.625, 0.375], [0.375, 0.625], [0.5, 0.5]], atol=EXACT)
    (check,) = check_formation_weights(topo)
    assert not check.rows_agree and not check.matches_closed_form
    assert "not rank one" in check.message


def test_rank_one_pinning_with_several_pinned_agents() -> None:
    # a1 and a3 both see T1 (g=1) and T2 (g=3): eta = 1 [1, 3] / 4 for every agent.
    path = (UndirectedEdge("a1", "a2", 2.0), UndirectedEdge("a2", "a3", 0.5))
    pins = (Pin("T1", "a1", 1.0), Pin("T2", "a1", 3.0), Pin("T1", "a3", 1.0), Pin("T2", "a3", 3.0))
    topo = Topology(("a1", "a2", "a3"), (("a1", "a2", "a3"),), ("G",), ("T1", "T2"), path, (),
                    pins)
    (check,) = check_formation_weights(topo)
    assert check.rows_agree and check.matches_closed_form
    np.testing.assert_allclose(check.eta, np.tile([0.25, 0.75], (3, 1)), atol=EXACT)


@pytest.mark.parametrize(("change", "fragment"), [
    (dict(groups=(("cf1", "cf2", "cf3"), ("cf3", "cf4", "cf5", "cf6"))), "'cf3' is in groups"),
    (dict(undirected=(UndirectedEdge("cf1", "cf9", 1.0),)), "unknown agent 'cf9'"),
    (dict(undirected=(UndirectedEdge("cf1", "cf4", 1.0),)), "joins groups 'A' and 'B'"),
    (dict(undirected=(UndirectedEdge("cf1", "cf2", -1.0),)), "'weight' must be > 0"),
    (dict(directed=(DirectedEdge("cf1", "cf2", 1.0),)), "both agents are in group 'A'"),
    (dict(pins=(Pin("T9", "cf1", 1.0),)), "unknown target 'T9'"),
    (dict(pins=(Pin("T1", "cf1", 0.0),)), "'gain' must be > 0"),
    (dict(pins=(Pin("T1", "cf1", 1.0), Pin("T1", "cf1", 2.0))), "duplicate pin"),
])
def test_structural_errors_name_the_culprit(change, fragment) -> None:
    base = two_group_topology()
    fields = dict(agents=base.agents, groups=base.groups, group_names=base.group_names,
                  targets=base.targets, undirected=base.undirected, directed=base.directed,
                  pins=base.pins)
    fields.update(change)
    with pytest.raises(TopologyError, match=fragment):
        Topology(**fields)
