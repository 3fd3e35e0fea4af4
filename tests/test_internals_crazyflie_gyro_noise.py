"""The gyroscope noise reaching the crazyflie's firmware (``fw_gyro_noise``, issue 20 item 6):
the plant's own 1 kHz generator against an integer implementation and its statistics, and
the first noisy reading against a hand computation through the sensor filter."""

from __future__ import annotations

import functools
import math

import casadi as ca
import numpy as np
import pytest

from niswarm.models import (
    CRAZYFLIE_INPUT_NAMES,
    CRAZYFLIE_STATE_NAMES,
    CrazyflieParams,
    CrazyflieParamsError,
    crazyflie_step_function,
    lpf2p_coefficients,
)
from niswarm.models._cf_noise import gyro_noise_seed, minstd_normals

_IX = {n: i for i, n in enumerate(CRAZYFLIE_STATE_NAMES)}


def _lehmer(seed: int, n: int) -> list[int]:
    """Park-Miller-Stockmeyer in Python integers: s <- 48271 s mod (2^31 - 1)."""
    out, s = [], seed % (2**31 - 2) + 1
    for _ in range(n):
        s = 48271 * s % (2**31 - 1)
        out.append(s)
    return out


@functools.cache
def _draw() -> ca.Function:
    s = ca.SX.sym("s")
    new, normals = minstd_normals(s)
    return ca.Function("draw", [s], [new, normals])


def _normals(seed: int) -> list[float]:
    """The three normals of the first tick by Box-Muller on the integer generator's draws."""
    u = [v / (2**31 - 1) for v in _lehmer(seed, 4)]
    r1, r2 = math.sqrt(-2 * math.log(u[0])), math.sqrt(-2 * math.log(u[2]))
    return [r1 * math.cos(2 * math.pi * u[1]), r1 * math.sin(2 * math.pi * u[1]), r2 * math.cos(2 * math.pi * u[3])]


def test_generator_is_the_integer_lehmer_sequence_and_gives_unit_normals() -> None:
    draw = _draw()
    s = float(gyro_noise_seed(ca.DM(12345.0)))
    ref = _lehmer(12345, 4 * 5000)
    rows = []
    for k in range(5000):
        s_new, n = draw(s)
        s = float(s_new)
        assert s == ref[4 * k + 3]  # exact: every product below 2^53
        rows.append(np.array(n).ravel())
    x = np.array(rows)
    assert np.all(np.abs(x.mean(axis=0)) < 4.0 / math.sqrt(len(x)))
    assert np.all(np.abs(x.std(axis=0) - 1.0) < 0.03)
    corr = np.corrcoef(x.T)
    assert np.max(np.abs(corr - np.eye(3))) < 0.05
    assert float(gyro_noise_seed(ca.DM(2.0**53 - 1.0))) == (2**53 - 1) % (2**31 - 2) + 1


def test_the_first_noisy_reading_is_the_filtered_draw() -> None:
    """Tick 1 from the same state with and without the noise: the readings differ by the
    filter's b0 times the draw, density / sqrt(1 ms) each, plus the bias (deg/s)."""
    step, init = crazyflie_step_function(substeps=1)
    u = np.zeros(len(CRAZYFLIE_INPUT_NAMES))
    u[CRAZYFLIE_INPUT_NAMES.index("setpoint_count")] = -1.0
    bias = (0.01, -0.02, 0.005)
    on = CrazyflieParams(init_pos=(0, 0, 1), imu_seed=7.0, fw_gyro_noise=1.0, imu_gyro_bias=bias)
    off = on.with_overrides(fw_gyro_noise=0.0)
    x_on = np.array(step(np.array(init(on.values())).ravel(), u, on.values())).ravel()
    x_off = np.array(step(np.array(init(off.values())).ravel(), u, off.values())).ravel()
    b0 = float(lpf2p_coefficients(1000.0, on.gyro_lpf_cutoff)[0])
    want = [b0 * (b + on.imu_gyro_noise_density / math.sqrt(1e-3) * n) * 180 / math.pi
            for b, n in zip(bias, _normals(7))]
    got = [x_on[_IX[f"fw.gyro.{c}"]] - x_off[_IX[f"fw.gyro.{c}"]] for c in "xyz"]
    assert got == pytest.approx(want, rel=1e-9, abs=1e-15)
    assert x_on[_IX["fw.rng"]] == _lehmer(7, 4)[-1]
    # the PWM the noise moves is the controller's (the rate PID reads the filtered gyro)
    rest = [i for n, i in _IX.items()
            if not n.startswith(("fw.gyro", "fw.rng", "fw.pid", "fw.control", "pwm", "imu", "fw.imu_sum.gyro"))]
    assert np.array_equal(x_on[rest], x_off[rest])


def test_the_switch_is_validated() -> None:
    with pytest.raises(CrazyflieParamsError, match="'fw_gyro_noise' must be 0 or 1"):
        CrazyflieParams(fw_gyro_noise=0.5)
