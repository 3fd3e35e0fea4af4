"""Our inner loop on RotorPy 3.0's Crazyflie against our model with RotorPy's parameters.

``benchmarks/rotorpy_crosscheck.py`` holds the simulations (docs/quadcopter.md, "Cross-check
against RotorPy"); these tests check its agreement figures against analysis:

* at trim both stay at rest (mixer, spin directions, quaternion order, hover thrust agree);
* the only first-order differences are RotorPy's rotor-speed lag (ω' = (ω_c − ω)/τ
  instead of our T' = (T_c − T)/τ: less collective thrust whenever the commands move) and
  its rotor drag scaling with Σ ω_i (ours: with 4 ω_hover).  For a vertical step with
  drag off, the thrust loss is exactly −4 k_eta Δω² e(1 − e), e = exp(−t/τ), so the
  altitude gap has a closed form; with drag and for a horizontal step, the gap predicted
  from the recorded force differences (``Trajectory.predicted_offset``) must explain it.

RotorPy is a test dependency (pyproject ``test`` extra): a missing package fails here.
"""

from __future__ import annotations

import math

import numpy as np
from bench_helpers import benchmark_module


def _bench():
    return benchmark_module("rotorpy_crosscheck")  # imports rotorpy: ImportError (a failure) if missing


BENCH = _bench()
QP = BENCH.ROTORPY_CRAZYFLIE


def _runs(case, *, drag: bool):
    model = BENCH.OurModel(BENCH.matched_params(QP, drag=drag))
    x0 = model.x_hover[:17].copy()
    steps = round(case.duration / BENCH.H)
    rp = BENCH.simulate_rotorpy(model, QP, x0, case.command(), steps, aero=drag)
    ours = BENCH.simulate_ours(model, x0, case.command(), steps, sampled=True)
    return rp, ours, x0


def _lag_loss_integral(t: float, tau: float) -> float:
    """∫0^t ∫0^s e(1 − e) du ds, e = exp(−u/τ) [s²] (0 for t <= 0)."""
    if t <= 0.0:
        return 0.0
    return tau * t / 2.0 - tau**2 * (1.0 - math.exp(-t / tau)) + tau**2 / 4.0 * (1.0 - math.exp(-2.0 * t / tau))


def test_rotor_order_matches_the_crazyflie_layout() -> None:
    # ours 1 front-right, 2 rear-right, 3 rear-left, 4 front-left = RotorPy r2, r3, r4, r1
    assert BENCH.rotor_order(QP) == (1, 2, 3, 0)


def test_hover_trim_stays_at_rest_on_both_plants() -> None:
    rp, ours, x0 = _runs(BENCH.Case("trim", 0.2, BENCH.step_command(0, size=0.0)), drag=True)
    assert np.max(np.abs(rp.pos - x0[0:3])) <= 1e-12
    assert np.max(np.abs(ours.pos - x0[0:3])) <= 1e-12
    assert np.max(BENCH.attitude_angle(rp.quat, ours.quat)) <= 1e-12


def test_vertical_step_without_drag_gap_is_the_rotor_speed_lag_loss() -> None:
    # a_cmd.z = 1 m/s2 for 1 s: the rotor-speed command jumps by Δω = ω_c − ω0 and back;
    # RotorPy's collective falls short of ours by 4 k Δω² e(1 − e) after each jump (exact
    # for a constant command from rest), so Δz(t) = −(4 k Δω²/m) [g(t) + g(t − 1)].
    t_end, t_step, tau = 1.5, 1.0, QP["tau_m"]
    rp, ours, _ = _runs(BENCH.Case("z", t_end, BENCH.step_command(2, length=t_step)), drag=False)
    w0 = BENCH.hover_rotor_speed(QP)
    dw = math.sqrt(QP["mass"] * (9.81 + 1.0) / (4.0 * QP["k_eta"])) - w0
    loss = 4.0 * QP["k_eta"] * dw**2 / QP["mass"]
    expected = -loss * (_lag_loss_integral(t_end, tau) + _lag_loss_integral(t_end - t_step, tau))
    gap = rp.pos[-1] - ours.pos[-1]
    assert expected < -1e-3  # a real effect: -1.7 mm after 1.5 s
    # tolerance: the second jump starts from a lag not quite settled, exp(-1 s/τ) = 9e-7
    # relative; RotorPy's RK45 (rtol 1e-10) and our RK4 at h = 1 ms (error of
    # exp(-h/τ) ~ 4e-12 per step) are far below.  Hence 1e-5 relative.
    assert abs(gap[2] - expected) <= 1e-5 * abs(expected)
    assert np.max(np.abs(gap[0:2])) <= 1e-12  # a vertical step cannot move x, y


def test_vertical_step_with_drag_is_explained_by_thrust_and_drag_scaling() -> None:
    rp, ours, _ = _runs(BENCH.Case("z", 1.0, BENCH.step_command(2, length=0.5)), drag=True)
    gap = rp.pos - ours.pos
    residual = gap - rp.predicted_offset(QP["mass"])
    # linear prediction of a linear effect (level body, Σω shift and velocity both
    # first order): what is left is second order, < 1 % of the gap (measured 1e-4).
    assert np.max(np.abs(gap[:, 2])) > 1e-3
    assert np.max(np.linalg.norm(residual, axis=1)) <= 0.01 * np.max(np.abs(gap[:, 2]))


def test_horizontal_step_agrees_up_to_the_predicted_motor_and_drag_gap() -> None:
    # a_cmd.x = 1 m/s2 for 0.5 s, 1.5 s simulated, RotorPy aero on.
    rp, ours, _ = _runs(BENCH.Case("x", 1.5, BENCH.step_command(0, length=0.5)), drag=True)
    gap = rp.pos - ours.pos
    residual = gap - rp.predicted_offset(QP["mass"])
    att = BENCH.attitude_angle(rp.quat, ours.quat)
    tilt = np.max(BENCH.tilt(ours.quat))
    # Same tilt to 1 % of the commanded tilt atan(1/9.81) = 0.10 rad: the roll/pitch
    # loop sees RotorPy's rotor-speed lag only through differential thrusts of 2 % of
    # hover (second order: measured 5e-4 rad = 0.5 %).
    assert abs(tilt - math.atan(1.0 / 9.81)) <= 0.01
    assert np.max(att) <= 0.01 * tilt
    # What the force-excess prediction leaves is the hub-velocity rotor drag and the
    # attitude gap above (g · 5e-4 rad over ~1 s): <= 10 % of the gap (measured ~5 %).
    assert np.max(np.linalg.norm(gap, axis=1)) > 1e-3
    assert np.max(np.linalg.norm(residual, axis=1)) <= 0.10 * np.max(np.linalg.norm(gap, axis=1))
