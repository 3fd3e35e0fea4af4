"""White position noise through the linear loop (issue 10): for double-integrator agents
the steady covariance of the tracking error equals the stationary covariance of the
sampled closed loop from the discrete Lyapunov equation, to within the Monte-Carlo error;
without an estimator and with the steady-state Kalman filter in the loop (the filter is
linear and time-invariant, so the joint loop is too)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import scipy.linalg
from run_helpers import SCENARIOS

from niswarm.models import discretise_zoh, laplacians
from niswarm.orchestrator import loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology
from niswarm.orchestrator.stages import CommandKalmanFilter

STD = 0.1  # m, the paper's LPS accuracy
Q_PSD = 0.01  # m^2/s^3, the estimator's acceleration intensity
T_STEADY, DURATION, SEEDS = 20.0, 100.0, (0, 1, 2, 3)


def _scenario(seed: int, estimator: bool = False) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["seed"] = seed
    data["simulation"]["duration"] = DURATION
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": [
        [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]}
    data["plant"] = {"model": "double-integrator"}
    data["measurement"] = {"position_noise_std": STD}
    if estimator:
        data["estimator"] = {"kind": "command-kalman", "acceleration_psd": Q_PSD}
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


def _mode_with_estimator(lam: float, sigma: float, h: float, N) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """The same loop with the filter between fix and base station: state
    (p, v, x_c, p_hat, v_hat); u_k = sigma (C x_c + D lam p_hat_k); the filter predicts
    with u_k and corrects with the fix p_{k+1} + n_{k+1} (gain K)."""
    Ad, Bd = discretise_zoh(N, h)
    K = CommandKalmanFilter(step=h, acceleration_psd=Q_PSD, fix_std=STD).K
    nc = Ad.shape[0]
    size = nc + 4
    ip, iv, ic, ih, iw = 0, 1, slice(2, 2 + nc), 2 + nc, 3 + nc
    u = np.zeros(size)  # u_k as a row over the state
    u[ic], u[ih] = sigma * N.C[0], sigma * N.D[0, 0] * lam
    M = np.zeros((size, size))
    M[ip, ip], M[ip, iv] = 1.0, h
    M[ip] += 0.5 * h * h * u
    M[iv, iv] = 1.0
    M[iv] += h * u
    M[ic, ic] = Ad
    M[ic, ih] = Bd[:, 0] * lam
    pred_p = np.zeros(size)
    pred_p[ih], pred_p[iw] = 1.0, h
    pred_p += 0.5 * h * h * u
    pred_v = np.zeros(size)
    pred_v[iw] = 1.0
    pred_v += h * u
    innovation = M[ip] - pred_p  # p_{k+1} - p_hat^-_{k+1} (+ n_{k+1})
    M[ih] = pred_p + K[0] * innovation
    M[iw] = pred_v + K[1] * innovation
    G = np.zeros(size)
    G[ih], G[iw] = K[0], K[1]
    return M, G


@pytest.mark.parametrize("estimator", [False, True], ids=["raw-fixes", "kalman"])
def test_steady_error_covariance_is_the_discrete_lyapunov_solution(estimator: bool) -> None:
    sc = loads_scenario(_scenario(0, estimator)).scenario
    L_f = laplacians(scenario_topology(sc)).L_f.toarray()
    assert np.allclose(L_f, L_f.T)  # exp1: undirected, so modes are orthonormal
    lams, V = np.linalg.eigh(L_f)
    N, sigma, h = scenario_realisation(sc), sc.controller.sigma, sc.simulation.communication_step
    samples = []
    for seed in SEEDS:
        rec = run_scenario(loads_scenario(_scenario(seed, estimator))).recording
        e = rec.e[rec.t >= T_STEADY]  # (n, m, 3); the mean is 0 (static references)
        samples.append(np.einsum("ij,njd->nid", V.T, e))  # modal coordinates
    z = np.concatenate([s.transpose(0, 2, 1).reshape(-1, len(lams)) for s in samples])
    n_per_series = samples[0].shape[0]
    for j, lam in enumerate(lams):
        M, G = (_mode_with_estimator if estimator else _mode)(lam, sigma, h, N)
        assert np.max(np.abs(np.linalg.eigvals(M))) < 1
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
