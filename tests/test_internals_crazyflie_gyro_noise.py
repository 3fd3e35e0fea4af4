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


def test_the_fmus_tick_without_the_noise_is_the_tick_with_it_times_zero() -> None:
    """The FMU's tick (``model.update``) skips the generator when ``fw_gyro_noise`` is 0 (its
    state kept) and draws it when 1: either way every other state is the one of the tick that
    always draws and multiplies the noise by ``fw_gyro_noise`` (what the FMU did before), bit
    for bit and sign of zero, on states around hover with random commands."""
    from niswarm.models import crazyflie_model
    from niswarm.models._cf_controller import ControllerSymbols
    from niswarm.models._cf_params import CRAZYFLIE_PARAMETER_NAMES
    from niswarm.models._crazyflie import _NB, _NOISE0, _params, _tick

    nx, nu = len(CRAZYFLIE_STATE_NAMES), len(CRAZYFLIE_INPUT_NAMES)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", len(CRAZYFLIE_PARAMETER_NAMES))
    par = _params(p)
    always = ca.Function("always", [x, u, p], [ca.vertcat(x[:_NB], _tick(x, u, par, ControllerSymbols.of(par)),
                                                          x[_NOISE0:])])
    rng = np.random.default_rng(3)
    for on in (0.0, 1.0):
        params = CrazyflieParams(fw_gyro_noise=on, imu_gyro_bias=(0.01, -0.02, 0.005), imu_seed=11.0)
        model = crazyflie_model(params)
        pv = np.array(params.values())
        x0 = np.array(model.init(pv)).ravel()
        for k in range(40):
            xs = x0.copy()
            xs[:17] += rng.normal(0.0, 0.1, 17)
            xs[_IX["fw.tick"]], xs[_IX["sup.step"]] = k % 10, k % 40
            us = np.zeros(nu)
            us[:4] = rng.normal(0.0, 1.0, 4)
            us[CRAZYFLIE_INPUT_NAMES.index("setpoint_count")] = -1.0
            got = np.array(model.update(xs, us, pv, 1e-3)).ravel()
            want = np.array(always(xs, us, pv)).ravel()
            if on == 0.0:  # the generator is not drawn: its state stays
                assert got[_IX["fw.rng"]] == xs[_IX["fw.rng"]] != want[_IX["fw.rng"]]
                got[_IX["fw.rng"]] = want[_IX["fw.rng"]]
            assert np.array_equal(got, want) and np.array_equal(np.signbit(got), np.signbit(want)), (on, k)


def test_a_run_through_either_branch_of_the_tick_is_the_same_without_noise() -> None:
    """exp1_crazyflie (1 s, C loop) with the gyroscope noise switched on at density 0 and bias 0
    (the tick that draws the generator and adds 0) records what the run with it off does (the
    tick without the generator), every array bit for bit: the compiled branch is the same."""
    from run_helpers import SCENARIOS, same_run, unvalidated_plant

    from niswarm.orchestrator import load_scenario, run_scenario

    loaded = load_scenario(SCENARIOS / "exp1_crazyflie.toml")
    sc = loaded.scenario
    loaded = type(loaded)(sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"duration": 1.0})}),
                          loaded.source, loaded.text)
    silent = {"imu_gyro_noise_density": 0.0, "imu_gyro_bias.x": 0.0, "imu_gyro_bias.y": 0.0,
              "imu_gyro_bias.z": 0.0}
    off = run_scenario(unvalidated_plant(loaded, fw_gyro_noise=0.0, **silent), progress=False)
    on = run_scenario(unvalidated_plant(loaded, fw_gyro_noise=1.0, **silent), progress=False)
    assert off.completed and off.recording.n == 101
    same_run(off, on)
