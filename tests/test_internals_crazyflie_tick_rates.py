"""The crazyflie plant's tick split by the firmware loops it runs (1 kHz only, with the 500 Hz
attitude loops, with the 100 Hz velocity loops: a run-time branch, so that the loops a tick
does not run are not evaluated) gives the bits of the one tick that evaluates every loop and
selects (CasADi's SX ``if_else``), at all ten stabilizer steps, with and without the gyro
noise, from states holding −0.0 (where ``0 + v`` and ``v`` differ in sign)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from niswarm.models import CRAZYFLIE_INPUT_NAMES, CRAZYFLIE_STATE_NAMES, CrazyflieParams, crazyflie_model
from niswarm.models._cf_controller import CONTROLLER_MEMORY_NAMES, ControllerSymbols
from niswarm.models._crazyflie import _NB, _NOISE0, _params, _tick

_IX = {n: i for i, n in enumerate(CRAZYFLIE_STATE_NAMES)}
_NX, _NU = len(CRAZYFLIE_STATE_NAMES), len(CRAZYFLIE_INPUT_NAMES)


def _reference(drawn: bool, rates: tuple[bool | None, bool | None] = (None, None)) -> ca.Function:
    """The tick as one SX function (every loop evaluated, then selected)."""
    x, u, p = ca.SX.sym("x", _NX), ca.SX.sym("u", _NU), ca.SX.sym("p", len(CrazyflieParams().values()))
    par = _params(p)
    out = ca.vertcat(x[0:_NB], _tick(x, u, par, ControllerSymbols.of(par), drawn, rates), x[_NOISE0:_NX])
    return ca.Function("reference", [x, u, p], [out])


def _bits(v: ca.DM) -> np.ndarray:
    return np.asarray(v, dtype=np.float64).ravel().view(np.int64)


@pytest.mark.parametrize("noise", [0.0, 1.0])
def test_the_tick_variants_give_the_bits_of_the_selecting_tick(noise: float) -> None:
    params = CrazyflieParams().with_overrides(fw_gyro_noise=noise)
    model = crazyflie_model(params)
    p = np.array(params.values(), dtype=float)
    ref = _reference(drawn=noise != 0)
    rng = np.random.default_rng(7)
    x = np.array(model.init(p), dtype=float).ravel()
    memory = [_IX[n] for n in CONTROLLER_MEMORY_NAMES]
    seen = set()
    for k in range(40):
        u = np.zeros(_NU)
        u[0:3] = rng.normal(0.0, 2.0, 3)  # a_cmd
        u[3] = rng.normal(0.0, 0.5)       # yaw_cmd
        u[_NU - 1] = -1.0                 # setpoint_count: no watchdog
        x[0:_NB] += rng.normal(0.0, 1e-3, _NB)  # the body moves between ticks
        x[rng.choice(memory, 4, replace=False)] = -0.0
        got, want = model.update(x, u, p, 1e-3), ref(x, u, p)
        assert np.array_equal(_bits(got), _bits(want)), k  # bit for bit, the sign of 0 too
        seen.add(int(x[_IX["fw.tick"]]))
        x = np.array(got, dtype=float).ravel()
    assert seen == set(range(10))


def test_a_variant_at_the_wrong_step_differs() -> None:
    """The comparison above can fail: the 1-kHz-only variant at step 0 (a 100 Hz tick) does
    not give the selecting tick's state."""
    params = CrazyflieParams()
    p = np.array(params.values(), dtype=float)
    x = np.array(crazyflie_model(params).init(p), dtype=float).ravel()
    x[_IX["vel.x"]] += 0.3
    u = np.zeros(_NU)
    u[_NU - 1] = -1.0
    x[_IX["fw.tick"]] = 0.0  # a 100 Hz tick
    assert not np.array_equal(_bits(_reference(False, (False, False))(x, u, p)), _bits(_reference(False)(x, u, p)))
