"""The compiled crazyflie FMU against RotorPy 3.0's Multirotor fed the same motor commands
(issue 20 item 5(c); ``benchmarks/crazyflie_rotorpy.py`` prints the whole table).

With our rotor law set to what RotorPy can represent (ω' = (ω_c − ω)/τ, T = k_eta ω²) and no
drag, RotorPy's independent rigid body, geometry, thrust and yaw torque, fed the FMU's PWM
open loop tick by tick, must follow the FMU's flight to integrator precision: the goal of
the issue is 5 mm, measured below 1e-9 m on 3 s steps; here 1 µm on a 1 s step.
"""

from __future__ import annotations

import pytest
from bench_helpers import benchmark_module


def _bench():
    return benchmark_module("crazyflie_rotorpy")  # imports rotorpy: ImportError (a failure) if missing


BENCH = _bench()


@pytest.fixture(scope="module")
def runner(tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    return BENCH.FmuRunner(tmp_path_factory.mktemp("cf_rotorpy"))


def test_rotor_order_and_the_matched_rotor_law() -> None:
    p = BENCH.CrazyflieParams()
    qp = BENCH.rotorpy_params(BENCH.linear_rotors(p, drag=False), 0.12, drag=False)
    assert BENCH.rotor_order(qp) == (1, 2, 3, 0)  # ours FR, RR, RL, FL = RotorPy r2, r3, r4, r1
    # drone-models' law at hover: speed-up 1/k1, slow-down 1/(2 k2 w_h); their mean rate
    w_h = BENCH.hover_rotor_speed(p)
    assert 1.0 / BENCH.hover_rotor_rate(p) == pytest.approx(
        2.0 / (p.rotor_up_1 + 2.0 * p.rotor_down_2 * w_h), rel=1e-12)
    assert w_h * (p.rpm2thrust_1 + p.rpm2thrust_2 * w_h) == pytest.approx(p.mass * p.gravity / 4.0, rel=1e-12)


@pytest.mark.parametrize("case", [BENCH.Case("x step, 1 s", 1.0, BENCH.step_inputs(0, 1.0, 0.5)),
                                  BENCH.Case("z step, 1 s", 1.0, BENCH.step_inputs(2, 1.0, 0.5))],
                         ids=["x", "z"])
def test_rotorpy_fed_the_fmus_pwm_follows_its_flight(runner, case) -> None:  # noqa: ANN001
    (c,) = BENCH.run_case(runner, case, ("linear rotors, no drag",))
    assert c.travel_m > 0.1  # the manoeuvre moves (the test can fail)
    assert c.max_pos_m < 1e-6 and c.max_att_rad < 1e-8 and c.max_rotor_rel < 1e-9
