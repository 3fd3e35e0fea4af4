"""The agents' position estimator (issue 10 item 2, in the form built so far): a steady-state
Kalman filter on the constant-velocity model driven by the acceleration command."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
import scipy.linalg
from run_helpers import SCENARIOS

from niswarm.orchestrator import Measurement, loads_scenario, run_scenario, validate_scenario
from niswarm.orchestrator.stages import CommandKalmanFilter

H_STEP, Q_PSD, FIX_STD = 0.01, 0.5, 0.1


def test_steady_error_covariance_is_the_riccati_solution() -> None:
    """On trajectories of the filter's own model (white acceleration of PSD q on top of a
    known command), the a-posteriori error covariance is (I - K H) P-, P- from the DARE."""
    kf = CommandKalmanFilter(step=H_STEP, acceleration_psd=Q_PSD, fix_std=FIX_STD)
    rng = np.random.default_rng(11)
    m, n, start = 200, 4000, 1000  # 200 agents x 3 axes = 600 independent series
    chol = np.linalg.cholesky(kf.Q)
    x = np.zeros((2, m, 3))
    x[1] = rng.normal(0.0, 1.0, (m, 3))
    command = np.zeros((m, 3))
    errors = []
    for k in range(n):
        if k:
            x = np.einsum("ij,jmd->imd", kf.F, x) + kf.G[:, None, None] * command[None]
            x += np.einsum("ij,jmd->imd", chol, rng.standard_normal((2, m, 3)))
        z = x[0] + rng.normal(0.0, FIX_STD, (m, 3))
        estimate = kf.measure(Measurement(k, k * H_STEP, x[0], z, command))
        if k >= start:
            errors.append(estimate - x[0])
        command = np.sin(0.7 * k * H_STEP + np.arange(m)[:, None] * np.array([0.0, 1.0, 2.0]))
    e = np.array(errors)  # (n - start, m, 3)
    # the error obeys eps_k = A eps_{k-1} - (I - K H) w + K n, A = (I - K H) F: its
    # stationary covariance from the Lyapunov equation is the Riccati one (an identity)
    IKH = np.eye(2) - np.outer(kf.K, [1.0, 0.0])
    A = IKH @ kf.F
    P = scipy.linalg.solve_discrete_lyapunov(A, IKH @ kf.Q @ IKH.T + kf.r * np.outer(kf.K, kf.K))
    np.testing.assert_allclose(P, kf.P_post, rtol=1e-9)
    # standard error of the sample variance: sqrt(2/N sum_j R(j)^2), R(j) = (A^j P)_00
    R, Aj = [], np.eye(2)
    for _ in range(2000):
        R.append((Aj @ P)[0, 0])
        Aj = A @ Aj
    r2 = R[0] ** 2 + 2 * np.sum(np.square(R[1:]))
    se = np.sqrt(2 * r2 / e.shape[0] / (m * 3))
    measured = float(np.mean(e**2))
    assert abs(measured - kf.P_post[0, 0]) < 4 * se, (measured, kf.P_post[0, 0], se)
    assert se < 0.02 * kf.P_post[0, 0]  # a sharp check: 2 % standard error
    assert kf.P_post[0, 0] < 0.5 * FIX_STD**2  # the filter does reduce the fix noise
    # no bias: the mean error is within 5 standard errors of 0 (correlated samples)
    se_mean = np.sqrt((R[0] + 2 * np.sum(R[1:])) / e.shape[0] / (m * 3))
    assert abs(float(np.mean(e))) < 5 * se_mean


def _exp1(**sections: dict) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"]["duration"] = 25.0
    data["measurement"] = {"position_noise_std": 0.1}
    data.update(sections)
    return data


def test_quadcopters_settle_under_lps_noise_with_the_estimator() -> None:
    raw = run_scenario(loads_scenario(_exp1()))
    kalman = run_scenario(loads_scenario(_exp1(estimator={"kind": "command-kalman",
                                                          "acceleration_psd": 0.001})))
    assert raw.completed and kalman.completed
    rms_raw = raw.metrics["groups"]["A"]["segments"][0]["rms_e_norm_m"]
    rms_kf = kalman.metrics["groups"]["A"]["segments"][0]["rms_e_norm_m"]
    # measured (seed 0): 120.6 cm raw, 2.4 cm with the filter
    assert rms_raw > 0.5 and rms_kf < 0.03


def test_estimator_fields_are_validated() -> None:
    data = _exp1(estimator={"kind": "command-kalman"})
    data["measurement"] = {}
    assert any(p.path == "estimator.fix_std" for p in validate_scenario(data))
    assert any(p.path == "estimator.acceleration_psd"
               for p in validate_scenario(_exp1(estimator={"acceleration_psd": -1.0})))
    with pytest.raises(ValueError, match="'fix_std' must be > 0"):
        CommandKalmanFilter(step=0.01, acceleration_psd=1.0, fix_std=0.0)
