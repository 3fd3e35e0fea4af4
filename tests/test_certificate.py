"""Stability certificate: closed-loop roots, sigma sweep, sampled-data radius and max step."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.signal as ssig
from theory_cases import N_PAPER, SIGMA, ring_topology, two_group_topology

from niswarm.models import (
    CertificateError,
    DirectedEdge,
    TransferFunction,
    certificate,
    closed_loop_roots,
    diagonal_blocks,
    laplacians,
    largest_stable_step,
    realise,
    sampled_reference,
    sampled_spectral_radius,
    stable_sigma_range,
)

LAM_MIN = (5 - np.sqrt(17.0)) / 2  # smallest eigenvalue of L_f in Exp 1 (= 0.438447)


def z_domain_radius(tf: TransferFunction, sigma: float, lam: float, step: float) -> float:
    """Independent sampled-data radius from scipy's ZOH transfer functions.

    Plant 1/s^2 and N(s) (input xi_k held) discretised separately; the loop
    u = sigma lam N_d(z) P_d(z) u has characteristic polynomial
    den_p den_c - sigma lam num_p num_c.
    """
    num_p, den_p, _ = ssig.cont2discrete(([1.0], [1.0, 0.0, 0.0]), step, method="zoh")
    num_c, den_c, _ = ssig.cont2discrete((list(tf.num), list(tf.den)), step, method="zoh")
    poly = np.polysub(np.polymul(den_p, den_c),
                      sigma * lam * np.polymul(np.ravel(num_p), np.ravel(num_c)))
    return float(np.max(np.abs(np.roots(np.trim_zeros(poly, "f")))))


def test_exp1_slowest_pair_matches_issue() -> None:
    cert = certificate(controller=N_PAPER, sigma=SIGMA, topology=ring_topology(), step=0.01)
    assert cert.ok, cert.problems()
    group, mode = cert.slowest
    assert group == "G"
    assert mode.eigenvalue == pytest.approx(0.438447, abs=5e-7)  # issue: 6 decimals
    assert mode.slowest.real == pytest.approx(-0.426969, abs=5e-7)
    assert mode.slowest.imag == pytest.approx(0.881172, abs=5e-7)


def test_roots_solve_the_characteristic_cubic() -> None:
    # s^3 + 10 s^2 + k s + k with k = sigma lam: each root must make it vanish.
    k = SIGMA * LAM_MIN
    roots = closed_loop_roots(N_PAPER, sigma=SIGMA, eigenvalue=LAM_MIN)
    assert roots.size == 3
    residual = np.abs(roots**3 + 10 * roots**2 + k * roots + k)
    assert np.max(residual) < 1e-11  # cubic with O(10) coefficients: round-off
    # Vieta: sum of roots = -10, product = -k.
    assert np.sum(roots).real == pytest.approx(-10.0, abs=1e-12)
    assert np.prod(roots).real == pytest.approx(-k, rel=1e-12)


def test_state_space_controller_gives_same_roots() -> None:
    ss_roots = closed_loop_roots(realise(N_PAPER), sigma=SIGMA, eigenvalue=LAM_MIN)
    tf_roots = closed_loop_roots(N_PAPER, sigma=SIGMA, eigenvalue=LAM_MIN)
    np.testing.assert_allclose(np.sort_complex(ss_roots), np.sort_complex(tf_roots), atol=1e-10)


def test_exp1_stable_for_every_sigma() -> None:
    # Routh on s^3 + 10 s^2 + a s + a (a = sigma lam > 0): 10 a > a, always stable.
    eigs = np.linalg.eigvalsh(diagonal_blocks(ring_topology())[0])
    sweep = stable_sigma_range(N_PAPER, eigenvalues=eigs, sigma_min=0.01, sigma_max=1e4)
    assert sweep.all_stable and sweep.unstable_sigmas == ()
    assert sweep.sigmas[0] == pytest.approx(0.01) and sweep.sigmas[-1] == pytest.approx(1e4)
    assert max(sweep.max_real_part) < 0


def test_flipped_sign_is_unstable() -> None:
    # Theory notes: u = -sigma N(s) xi (N(0) > 0 here) gives s^3 + 10 s^2 - k s - k,
    # which has a real root in the right half plane (Descartes: one sign change).
    flipped = TransferFunction((1.0, 1.0), (1.0, 10.0))
    cert = certificate(controller=flipped, sigma=SIGMA, topology=ring_topology(), step=0.01)
    assert not cert.ok and not cert.continuous_stable
    _, mode = cert.slowest
    assert mode.slowest.real > 0 and mode.slowest.imag == 0
    assert any("closed-loop pole" in p for p in cert.problems())


def test_sampled_radius_matches_z_domain() -> None:
    for lam in np.linalg.eigvalsh(diagonal_blocks(two_group_topology())[1]):
        for step in (0.001, 0.01, 0.05):
            ours = sampled_spectral_radius(N_PAPER, sigma=SIGMA, eigenvalues=[lam], step=step)
            # Two different discretisations of the same loop: agree to round-off of
            # polynomial roots near a double root at z = 1.
            assert ours == pytest.approx(z_domain_radius(N_PAPER, SIGMA, lam, step), abs=1e-7)


def test_largest_stable_step_is_the_first_crossing() -> None:
    eigs = np.linalg.eigvalsh(diagonal_blocks(ring_topology())[0])
    h_max = largest_stable_step(N_PAPER, sigma=SIGMA, eigenvalues=eigs)
    assert h_max is not None and 0.05 < h_max < 0.5

    def radius(step: float) -> float:
        return max(z_domain_radius(N_PAPER, SIGMA, lam, step) for lam in eigs)

    assert radius(h_max * (1 - 1e-4)) < 1 < radius(h_max * (1 + 1e-4))
    assert all(radius(h) < 1 for h in np.linspace(1e-3, h_max * 0.999, 25))


def test_certificate_at_too_large_step_fails() -> None:
    cert = certificate(controller=N_PAPER, sigma=SIGMA, topology=ring_topology(), step=0.2)
    assert cert.continuous_stable and not cert.sampled.stable and not cert.ok
    assert cert.sampled.max_stable_step < 0.2
    assert any("sampled-data loop unstable" in p for p in cert.problems())


def test_exp2_certificate_groups_and_json() -> None:
    cert = certificate(controller=realise(N_PAPER), sigma=SIGMA, topology=two_group_topology(),
                       step=0.01)
    assert cert.ok, cert.problems()
    assert [g.group for g in cert.groups] == ["A", "B"]
    eig_b = sorted(m.eigenvalue for m in cert.groups[1].modes)
    np.testing.assert_allclose(eig_b, [2 - np.sqrt(2), 2 + np.sqrt(2), 4], atol=1e-12)
    data = json.loads(json.dumps(cert.to_dict()))
    assert data["ok"] is True and data["dc_gain"] == pytest.approx(-0.1)
    assert data["assumptions"]["group_order"] == ["A", "B"]
    assert data["formation"][0]["eta"][0] == pytest.approx([0.5, 0.5, 0.0], abs=1e-12)
    assert data["slowest_pole"]["pole"]["re"] == pytest.approx(-0.426969, abs=5e-7)
    assert data["sampled"]["spectral_radius"] < 1
    assert cert.sampled.spectral_radius == pytest.approx(
        max(z_domain_radius(N_PAPER, SIGMA, lam, 0.01)
            for g in cert.groups for lam in [m.eigenvalue for m in g.modes]), abs=1e-7)


def test_certificate_reports_non_sni_and_broken_assumption() -> None:
    cert = certificate(controller=TransferFunction((1.0,), (1.0, -1.0)), sigma=SIGMA,
                       topology=two_group_topology(directed=(DirectedEdge("cf1", "cf6", 1.0),)),
                       step=0.01)
    assert not cert.ok
    problems = " | ".join(cert.problems())
    assert "right half plane" in problems and "'cf6'" in problems


def test_group_cycle_uses_whole_network_eigenvalues() -> None:
    links = (DirectedEdge("cf1", "cf6", 1.0), DirectedEdge("cf2", "cf6", -1.0),
             DirectedEdge("cf4", "cf3", 1.0), DirectedEdge("cf5", "cf3", -1.0))
    cert = certificate(controller=N_PAPER, sigma=SIGMA,
                       topology=two_group_topology(directed=links), step=0.01)
    assert [g.group for g in cert.groups] == ["<network>"]
    assert len(cert.groups[0].modes) == 6 and not cert.ok


@pytest.mark.parametrize(("kwargs", "fragment"), [
    (dict(sigma=0.0, step=0.01), "'sigma' must be > 0"),
    (dict(sigma=-1.0, step=0.01), "'sigma' must be > 0"),
    (dict(sigma=SIGMA, step=0.0), "'step' must be > 0"),
])
def test_certificate_rejects_bad_numbers(kwargs, fragment) -> None:
    with pytest.raises(CertificateError, match=fragment):
        certificate(controller=N_PAPER, topology=ring_topology(), **kwargs)


@pytest.mark.parametrize(("factor", "decays"), [(0.95, True), (1.05, False)])
def test_network_simulation_agrees_with_largest_stable_step(factor, decays) -> None:
    # Cross-check of the per-mode radius against the whole-network sampled reference:
    # constant inputs, 1500 steps; radius ~0.976 (0.95 h*) or ~1.025 (1.05 h*), so the
    # deviation from the formation shrinks below 1e-6 m or grows beyond 1e6 m.
    topo = ring_topology()
    eigs = np.linalg.eigvalsh(diagonal_blocks(topo)[0])
    h_max = largest_stable_step(N_PAPER, sigma=SIGMA, eigenvalues=eigs)
    lap = laplacians(topo)
    h0 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    r0 = np.array([[0.0, 0.0, 1.0]])
    p0 = np.array([(0.6, -0.3, 0.5), (0.4, 0.7, 0.6), (-0.8, 0.3, 0.4), (-0.2, -0.9, 0.5)])
    sol = sampled_reference(L_f=lap.L_f, L_tau=lap.L_tau, controller=realise(N_PAPER),
                            sigma=SIGMA, p0=p0, v0=np.zeros((4, 3)), formation=lambda t: h0,
                            targets=lambda t: r0, step=factor * h_max, n_steps=1500)
    final = np.max(np.abs(sol.y[-1] - h0 - r0))
    assert (final < 1e-6) if decays else (final > 1e6)
