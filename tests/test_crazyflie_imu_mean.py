"""What the Crazyflie's EKF predicts with: the IMU averaged over the prediction interval.

* The crazyflie plant's ``imu_mean.*`` outputs at each 10 ms point equal an independent
  mean of the firmware's ten 1 kHz readings of the interval (``fw.gyro.*`` [deg/s] /
  ``fw.acc.*``, read tick by tick from the plant's own step function, in manoeuvring
  flight), plus the same bias and per-step noise as ``imu.*`` (the specific force divided by
  the firmware's scale |b + g e_z| / g, ``processAccScale`` at rest), to 1e-12 (relative); the
  last-tick ``imu.*`` differs from that mean by far more (the point sample the EKF took
  before).
* The EKF's output at t_k predicts with the IMU given AT t_k (the interval just ended, as
  ``estimator_kalman.c`` predicts at the end of each 10 ms with its accumulated mean): with
  no measurement, q(t_1) = q(t_0) ⊗ exp(ω₁ h) (normalised, with the firmware's 1e-6 guards
  on the angle and the norm) for the rate ω₁ written at t_1, whatever rate was written at
  t_0 (exact trigonometry: ``cmsis_trig`` = 0), to 1e-12.
"""

from __future__ import annotations

import math

import numpy as np
from ekf_helpers import EkfRunner

from niswarm.models import (
    CRAZYFLIE_INPUT_NAMES,
    CRAZYFLIE_STATE_NAMES,
    IMU_MEAN_OUTPUT_NAMES,
    CrazyflieParams,
    crazyflie_model,
    crazyflie_step_function,
)

_IX = {n: i for i, n in enumerate(CRAZYFLIE_STATE_NAMES)}
_READINGS = [_IX[f"fw.gyro.{c}"] for c in "xyz"] + [_IX[f"fw.acc.{c}"] for c in "xyz"]


def test_imu_mean_is_the_mean_of_the_intervals_readings() -> None:
    params = CrazyflieParams(imu_acc_bias=(0.1, -0.1, 0.05), imu_gyro_bias=(0.01, -0.02, 0.005))
    p = np.array(params.values())
    tick, init = crazyflie_step_function(substeps=1)
    model = crazyflie_model(params)
    names = [v.name for v in model.outputs]
    mean_cols = [names.index(n) for n in IMU_MEAN_OUTPUT_NAMES]
    point_cols = [names.index(n.replace("imu_mean.", "imu.", 1)) for n in IMU_MEAN_OUTPUT_NAMES]
    x = np.array(init(p)).ravel()
    noise = [_IX[n] for n in CRAZYFLIE_STATE_NAMES if n.startswith("imu.noise.") and n != "imu.noise.steps"]
    rng = np.random.default_rng(3)
    u = np.zeros(len(CRAZYFLIE_INPUT_NAMES))
    worst, gap = 0.0, 0.0
    for _ in range(15):
        u[0:3] = rng.uniform(-1.5, 1.5, 3)  # a new command every 10 ms: manoeuvring flight
        readings = []
        for _ in range(10):
            x = np.array(tick(x, u, p)).ravel()
            readings.append(x[_READINGS])
        x[noise] = rng.standard_normal(6)  # the FMU's per-step noise draw
        mean = np.mean(readings, axis=0)
        b = np.array(params.imu_acc_bias)
        scale = np.linalg.norm(b + [0.0, 0.0, params.gravity]) / params.gravity  # processAccScale at rest
        want = np.concatenate([
            (mean[3:6] + b + params.imu_acc_noise_density * x[noise[0:3]]) / scale,
            np.radians(mean[0:3]) + np.array(params.imu_gyro_bias)
            + params.imu_gyro_noise_density * x[noise[3:6]]])
        y = np.array(model.output(x, u, p)).ravel()
        worst = max(worst, float(np.max(np.abs(y[mean_cols] - want) / np.maximum(np.abs(want), 1.0))))
        gap = max(gap, float(np.max(np.abs(y[point_cols][3:6] - want[3:6]))))
    assert worst < 1e-12
    assert gap > 1e-3  # rad/s: the last tick's gyro is not the interval's mean


_EPS = 1e-6  # kalman_core.c guards the rotation angle and the quaternion norm with it


def _exp(v: np.ndarray) -> np.ndarray:
    """kalman_core.c's delta quaternion of the rotation vector v."""
    angle = float(np.linalg.norm(v)) + _EPS
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * v / angle])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def test_ekf_predicts_with_the_imu_of_the_interval_just_ended() -> None:
    h = 0.01
    ekf = EkfRunner(slots=1, anchors=1, params={"cmsis_trig": 0.0})
    x = ekf.init()
    q0 = x[6:10, 0].copy()
    acc = [0.0, 0.0, 9.81]
    stale, fresh = np.array([0.3, -0.2, 0.1]), np.array([-0.5, 0.4, 0.25])
    quiet = (np.zeros(1), np.zeros(1))
    x = ekf.step(x, ekf.inputs(acc, stale, *quiet), h)  # t_0: no prediction yet
    y = ekf.output(x, ekf.inputs(acc, fresh, *quiet))  # t_1: predicted over [t_0, t_1]
    got = np.array([y[f"q.{c}"][0] for c in "wxyz"])
    want = _qmul(q0, _exp(fresh * h))
    want = want / (np.linalg.norm(want) + _EPS)
    assert np.max(np.abs(got - want)) < 1e-12
