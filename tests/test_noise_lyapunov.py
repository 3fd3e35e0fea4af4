"""White position noise through the linear loop (issue 10): for double-integrator agents
the steady covariance of the tracking error equals the stationary covariance of the
sampled closed loop from the discrete Lyapunov equation, to within the Monte-Carlo error."""

from __future__ import annotations

import tomllib

import numpy as np
import scipy.linalg
from run_helpers import SCENARIOS

from niswarm.models import discretise_zoh, laplacians
from niswarm.orchestrator import loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology

STD = 0.1  # m, the paper's LPS accuracy
T_STEADY, DURATION, SEEDS = 20.0, 100.0, (0, 1, 2, 3)


def _scenario(seed: int) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["seed"] = seed
    data["simulation"]["duration"] = DURATION
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": [
        [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]}
    data["plant"] = {"model": "double-integrator"}
    data["measurement"] = {"position_noise_std": STD}
    return data


def _mode(lam: float, sigma: float, h: float, N) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """Sampled loop of one mode of L_f, state (p, v, x_c), and its noise input: the
    controller sees lam (p + n); u = sigma (C x_c + D lam (p + n)) held over the step."""
    Ad, Bd = discretise_zoh(N, h)
    n = Ad.shape[0]
    d, c = sigma * N.D[0, 0] * lam, sigma * N.C[0]
    G = np.concatenate([[0.5 * h * h * d, h * d], Bd[:, 0] * lam])
    M = np.zeros((n + 2, n + 2))
    M[0, :2], M[1, 1] = (1.0, h), 1.0
    M[:2, 2:] = np.outer([0.5 * h * h, h], c)
    M[2:, 2:] = Ad
    M[:, 0] += G
    return M, G


def test_steady_error_covariance_is_the_discrete_lyapunov_solution() -> None:
    sc = loads_scenario(_scenario(0)).scenario
    L_f = laplacians(scenario_topology(sc)).L_f.toarray()
    assert np.allclose(L_f, L_f.T)  # exp1: undirected, so modes are orthonormal
    lams, V = np.linalg.eigh(L_f)
    N, sigma, h = scenario_realisation(sc), sc.controller.sigma, sc.simulation.communication_step
    samples = []
    for seed in SEEDS:
        rec = run_scenario(loads_scenario(_scenario(seed))).recording
        e = rec.e[rec.t >= T_STEADY]  # (n, m, 3); the mean is 0 (static references)
        samples.append(np.einsum("ij,njd->nid", V.T, e))  # modal coordinates
    z = np.concatenate([s.transpose(0, 2, 1).reshape(-1, len(lams)) for s in samples])
    n_per_series = samples[0].shape[0]
    for j, lam in enumerate(lams):
        M, G = _mode(lam, sigma, h, N)
        P = scipy.linalg.solve_discrete_lyapunov(M, STD**2 * np.outer(G, G))
        expected = P[0, 0]
        # Monte-Carlo standard error of a sample variance of a Gaussian series of length n:
        # sqrt(2/n sum_k R(k)^2), R(k) = (M^k P)_00; 3 axes x len(SEEDS) series, independent
        R, Mk = [], np.eye(len(G))
        for _ in range(3000):
            R.append((Mk @ P)[0, 0])
            Mk = M @ Mk
        R = np.array(R)
        r2 = R[0] ** 2 + 2 * np.sum(R[1:] ** 2)
        se = np.sqrt(2 * r2 / n_per_series / (3 * len(SEEDS)))
        measured = float(np.mean(z[:, j] ** 2))
        assert abs(measured - expected) < 4 * se, (lam, measured, expected, se)
        assert se < 0.15 * expected  # the check is sharp enough to mean something
