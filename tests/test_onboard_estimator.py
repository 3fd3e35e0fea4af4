"""The sensing chain in the loop: IMU estimator FMU per agent, fix rate, outliers.

* The IMU's noise never reaches the flight: a run's trajectory does not depend on the
  plant's ``imu_seed`` (bit for bit), so a run without the estimator is today's run.
* Without an estimator, fixes every n steps are held in between (sample by sample).
* Outliers: their count is within 3 sigma of p * fixes (Bernoulli), each displaces the
  fix by exactly ``outlier_distance``.
* With ``estimator.kind = "imu-kalman"``: the estimation error is independent of the
  control loop (the filter is driven by measured acceleration), so its steady covariance
  per axis is the discrete Lyapunov solution of the filter's error dynamics
  e+ <- A e+ + (I - K H) w + K n, A = (I - K H) F, K from the filter's own Riccati
  equation, w the IMU's true noise (density^2 / h per sample), n the fix noise: the
  co-simulated error variance matches it within 4 Monte-Carlo standard errors (computed
  exactly from the autocovariance A^tau Sigma; 4 agents x 3 axes are independent series).
  The run is bit-identical per seed, runs on the Python path with the reason in run.json,
  and validation says where an estimator or fix setting does not fit.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
import scipy.linalg
from run_helpers import SCENARIOS

from niswarm.models import QuadcopterParams
from niswarm.orchestrator import loads_scenario, run_scenario, validate_scenario

H = 0.01
QA, QB, SIGMA = 1e-5, 1e-6, 0.1


class Probe:
    """Keeps the true and the received positions at every point."""

    def __init__(self) -> None:
        self.y: list[np.ndarray] = []
        self.seen: list[np.ndarray] = []

    def on_start(self, event: object) -> None:
        pass

    def on_step(self, event) -> None:  # noqa: ANN001
        self.y.append(event.y.copy())
        self.seen.append(event.y_measured.copy())

    def on_end(self, status: object) -> None:
        pass


def _exp1(duration: float, **sections: dict) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"]["duration"] = duration
    data["plant"] = {"model": "quadcopter"}
    data.update(sections)
    return data


def _run(data: dict) -> tuple[object, Probe]:
    probe = Probe()
    result = run_scenario(loads_scenario(data), observers=[probe])
    assert result.completed, result.status
    return result, probe


def test_the_imu_noise_never_reaches_the_flight() -> None:
    base, _ = _run(_exp1(2.0))
    other, _ = _run(_exp1(2.0, plant={"model": "quadcopter",
                                      "parameters": {"imu_seed": 123456789.0}}))
    quiet, _ = _run(_exp1(2.0, plant={"model": "quadcopter", "parameters": {
        "imu_acc_noise_density": 0.0, "imu_gyro_noise_density": 0.0}}))
    for run in (other, quiet):
        for field in ("y", "u", "xi", "q"):
            assert np.array_equal(getattr(base.recording, field), getattr(run.recording, field))


def test_without_an_estimator_fixes_every_n_steps_are_held() -> None:
    _, probe = _run(_exp1(1.0, measurement={"fix_every": 3}))
    y, seen = np.array(probe.y), np.array(probe.seen)
    for k in range(len(y)):
        assert np.array_equal(seen[k], y[k - k % 3])


def test_outliers_are_bernoulli_with_the_given_distance() -> None:
    p, distance = 0.2, 0.7
    _, probe = _run(_exp1(5.0, measurement={"outlier_probability": p,
                                            "outlier_distance": distance}))
    offset = np.linalg.norm(np.array(probe.seen) - np.array(probe.y), axis=2)
    hit = offset > 0
    assert np.allclose(offset[hit], distance, rtol=0, atol=1e-12)
    n = offset.size  # 501 points x 4 agents, a fix at every point
    assert abs(hit.sum() - p * n) < 3 * math.sqrt(n * p * (1 - p))


def _lyapunov_error() -> tuple[np.ndarray, np.ndarray]:
    """(Sigma, A): the steady covariance of (p, v, b) errors and their transition."""
    f = np.array([[1.0, H, -H * H / 2], [0.0, 1.0, -H], [0.0, 0.0, 1.0]])
    g = np.array([H * H / 2, H, 0.0])
    q = QA / H * np.outer(g, g)
    q[2, 2] = QB * H
    hm = np.array([[1.0, 0.0, 0.0]])
    prior = scipy.linalg.solve_discrete_are(f.T, hm.T, q, np.array([[SIGMA**2]]))
    gain = prior[:, :1] / (prior[0, 0] + SIGMA**2)
    ikh = np.eye(3) - gain @ hm
    a = ikh @ f
    rho = QuadcopterParams().imu_acc_noise_density  # the plant's true IMU noise
    q_true = rho**2 / H * np.outer(g, g)  # the true bias is constant: no walk
    return scipy.linalg.solve_discrete_lyapunov(a, ikh @ q_true @ ikh.T
                                                + gain @ gain.T * SIGMA**2), a


def test_imu_kalman_error_covariance_in_the_loop_is_its_lyapunov_solution() -> None:
    estimator = {"kind": "imu-kalman", "acceleration_psd": QA, "bias_psd": QB}
    data = _exp1(30.0, measurement={"position_noise_std": SIGMA}, estimator=estimator)
    result, probe = _run(data)
    assert result.run_info["loop_path"] == "python"
    assert "stage OnboardEstimator has no C kernel" in result.run_info["loop_path_reasons"]
    assert result.metrics["estimator"]["fixes"] == 4 * 3001
    err = (np.array(probe.seen) - np.array(probe.y))[1000:]  # after 10 s (P0 forgotten)
    sigma, a = _lyapunov_error()
    n, series = err.shape[0], err.shape[1] * err.shape[2]
    total, c = sigma[0, 0] ** 2, sigma.copy()
    for tau in range(1, n):  # Var of a mean of squares: (2/n) sum (1 - tau/n) C(tau)^2
        c = a @ c
        total += 2.0 * (1.0 - tau / n) * c[0, 0] ** 2
    se = math.sqrt(2.0 * total / n / series)
    measured = float((err**2).mean())
    assert abs(measured - sigma[0, 0]) < 4.0 * se, (measured, sigma[0, 0], se)
    assert se < 0.2 * sigma[0, 0]  # sharp enough to see a 20 % error
    assert math.sqrt(measured) < 0.2 * SIGMA  # a fifth of the raw fix noise

    again, probe2 = _run(data)
    assert np.array_equal(result.recording.y, again.recording.y)
    assert np.array_equal(np.array(probe.seen), np.array(probe2.seen))
    reseeded, _ = _run(data | {"seed": 1})
    assert not np.array_equal(result.recording.y, reseeded.recording.y)


@pytest.mark.parametrize(("change", "path"), [
    ({"plant": {"model": "double-integrator"},
      "estimator": {"kind": "imu-kalman"}, "measurement": {"position_noise_std": 0.1}},
     "estimator.kind"),
    ({"estimator": {"kind": "command-kalman"},
      "measurement": {"position_noise_std": 0.1, "fix_every": 2}}, "measurement.fix_every"),
    ({"measurement": {"outlier_probability": 0.1}}, "measurement.outlier_distance"),
    ({"estimator": {"kind": "imu-kalman"}}, "estimator.fix_std"),
])
def test_validation_says_where_the_sensing_does_not_fit(change: dict, path: str) -> None:
    data = _exp1(1.0)
    data.update(change)
    problems = validate_scenario(data)
    assert [p.path for p in problems] == [path], problems


def test_the_gate_drops_the_outliers_in_the_loop_at_a_lower_fix_rate() -> None:
    """Fixes every 2nd step, 20 % of them 2 m off (d^2 ~ 400 against the gate's 16.27):
    the filter is given a fix at exactly the even points and rejects the outliers, so the
    rejections are Binomial(fixes, 0.2) plus the gate's 0.1 % of good fixes."""
    p = 0.2
    estimator = {"kind": "imu-kalman", "acceleration_psd": QA, "bias_psd": QB}
    measurement = {"position_noise_std": SIGMA, "fix_every": 2, "outlier_probability": p,
                   "outlier_distance": 2.0}
    result, probe = _run(_exp1(10.0, measurement=measurement, estimator=estimator))
    stats = result.metrics["estimator"]
    n = 4 * 501  # points 0, 2, ..., 1000 for 4 agents
    assert stats["fixes"] == n and stats["accepted"] + stats["rejected"] == n
    assert abs(stats["rejected"] - p * n) < 3 * math.sqrt(n * p * (1 - p)) + 0.003 * n
    err = (np.array(probe.seen) - np.array(probe.y))[500:]
    assert np.sqrt((err**2).mean()) < 0.2 * SIGMA  # the outliers did not reach the estimate
