"""The quadcopter FMU (plant + inner loop) through fmpy: validation, hover, steps, limits.

Co-simulated as the orchestrator runs it: 10 ms communication step (inputs held over
each step), 1 ms RK4 integration step inside ``fmi2DoStep``.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu
from fmu_helpers import Instance, open_unit

from niswarm.fmus import build_fmu
from niswarm.models import (
    RISE_TIME_90,
    RISE_TIME_90_YAW,
    RISE_TIME_90_Z,
    QuadcopterParams,
    quadcopter_model,
)

COMM_STEP = 0.01  # s, the 100 Hz outer loop
INTEGRATION_STEP = 1e-3  # s
INPUTS = ("a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd")
OUTPUTS = ("pos.x", "pos.y", "pos.z", "vel.x", "vel.y", "vel.z", "q.w", "q.x", "q.y", "q.z",
           "omega.x", "omega.y", "omega.z", "thrust.1", "thrust.2", "thrust.3", "thrust.4")


@pytest.fixture(scope="session")
def quad_fmu(tmp_path_factory):
    out = tmp_path_factory.mktemp("quadcopter_fmu")
    return build_fmu(quadcopter_model(), out, integration_step=INTEGRATION_STEP)


def run(fmu, u, duration, start_values=None):
    """Outputs (17, n+1) at the communication points for a constant input u (4,)."""
    signal = np.array([(0.0, *u), (duration, *u)],
                      dtype=[("time", np.float64)] + [(n, np.float64) for n in INPUTS])
    res = simulate_fmu(str(fmu.path), start_time=0.0, stop_time=duration,
                       output_interval=COMM_STEP, input=signal, output=list(OUTPUTS),
                       start_values=start_values or {})
    assert np.allclose(np.diff(res["time"]), COMM_STEP, rtol=0, atol=1e-12)
    return res["time"], np.array([res[n] for n in OUTPUTS])


def acceleration(ys, params):
    """p'' from the outputs q and thrust.1..4: R e_z sum(T)/m - g e_z (3, n)."""
    w, x, y, z = ys[6:10]
    b3 = np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])
    return b3 * ys[13:17].sum(axis=0) / params.mass - np.array([[0], [0], [params.gravity]])


def tilt(ys):
    return np.arccos(np.clip(1 - 2 * (ys[7] ** 2 + ys[8] ** 2), -1.0, 1.0))


def reference(u, duration, params):
    """Independent run of the CasADi model: our own RK4 at 1 ms, outputs every 10 ms."""
    model = quadcopter_model(params)
    x, uu, p = (ca.SX.sym(n, k) for n, k in (("x", len(model.states)), ("u", len(model.inputs)),
                                             ("p", len(model.parameters))))
    u = (*u, 0.0, 0.0, 0.0, 0.0)  # still air, motors running
    h = INTEGRATION_STEP
    k1 = model.ode(x, uu, p)
    k2 = model.ode(x + h / 2 * k1, uu, p)
    k3 = model.ode(x + h / 2 * k2, uu, p)
    k4 = model.ode(x + h * k3, uu, p)
    step = ca.Function("rk4", [x, uu, p], [model.project(x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))])
    n = int(round(duration / h))
    pv = params.values()
    x0 = np.asarray(model.init(pv), float).ravel()
    xs = np.asarray(step.mapaccum(n)(x0, np.tile(np.asarray(u, float)[:, None], (1, n)),
                                     np.tile(np.asarray(pv)[:, None], (1, n))))
    xs = np.hstack([x0[:, None], xs])[:, ::int(round(COMM_STEP / h))]
    y = np.asarray(model.output(xs, np.zeros((len(model.inputs), xs.shape[1])), pv), float)
    return y[:len(OUTPUTS)]  # the states (the IMU's noise is drawn by the FMU, not here)


def test_fmu_validates_with_no_problems(quad_fmu):
    assert validate_fmu(str(quad_fmu.path)) == []


def test_fmu_hovers_10_s_with_less_than_1_mm_drift(quad_fmu):
    start = {"init_pos.x": 0.5, "init_pos.y": -1.0, "init_pos.z": 1.0}
    _, ys = run(quad_fmu, (0, 0, 0, 0), 10.0, start)
    drift = np.max(np.linalg.norm(ys[0:3] - np.array([[0.5], [-1.0], [1.0]]), axis=1))
    assert drift < 1e-3  # the acceptance bound; measured: 0 (exact trim)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_fmu_step_reaches_90_percent_within_the_rise_time(quad_fmu, axis):
    params = QuadcopterParams()
    u = [0.0, 0.0, 0.0, 0.0]
    u[axis] = 1.0
    t, ys = run(quad_fmu, u, 3.0)
    a = acceleration(ys, params)  # thrust acceleration: the inner loop's output
    rise = RISE_TIME_90 if axis < 2 else RISE_TIME_90_Z
    first_after = int(np.argmax(t >= rise - 1e-12))
    assert a[axis, first_after] >= 0.9  # 90 % reached by the rise time (0.153 / 0.166 s)
    assert a[axis, first_after - 1] < 0.9  # the 10 ms before, not yet (the figure is sharp)
    # No steady-state error (exact inversion; 1e-9 is round-off).
    assert np.allclose(a[:, -1], u[:3], rtol=0, atol=1e-9)


def test_fmu_matches_the_casadi_model_integrated_independently(quad_fmu):
    u = (1.0, -0.5, 0.3, 0.2)
    _, ys = run(quad_fmu, u, 1.0)
    expected = reference(u, 1.0, QuadcopterParams())
    # Same RK4 arithmetic in generated C and in CasADi's VM: agreement to round-off.
    assert np.max(np.abs(ys - expected)) < 1e-9


def test_fmu_yaw_step_reaches_90_percent_within_the_rise_time(quad_fmu):
    t, ys = run(quad_fmu, (0, 0, 0, 0.2), 3.0)
    w, x, y, z = ys[6:10]
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    first_after = int(np.argmax(t >= RISE_TIME_90_YAW - 1e-12))
    assert yaw[first_after] >= 0.9 * 0.2 and yaw[first_after - 1] < 0.9 * 0.2
    assert abs(yaw[-1] - 0.2) < 1e-9


def test_fmu_large_command_keeps_tilt_and_thrust_limits(quad_fmu):
    params = QuadcopterParams()
    _, ys = run(quad_fmu, (30, 0, 0, 0), 3.0)
    # No overshoot (critically damped) but for the products of inertia: measured 2.4e-9 rad.
    assert np.max(tilt(ys)) <= params.tilt_max + 1e-8
    assert np.min(ys[13:17]) >= params.motor_thrust_min - 1e-12
    assert np.max(ys[13:17]) <= params.motor_thrust_max + 1e-12
    assert np.allclose(acceleration(ys[:, -1:], params).ravel(),
                       [params.gravity * math.tan(params.tilt_max), 0, 0], rtol=0, atol=1e-9)


def test_fmu_parameters_are_settable_before_initialisation(quad_fmu):
    params = QuadcopterParams().with_overrides(mass=0.034, tilt_max=math.radians(10))
    start = {"mass": 0.034, "tilt_max": math.radians(10), "init_pos.z": 0.5}
    _, ys = run(quad_fmu, (30, 0, 0, 0), 3.0, start)
    assert ys[2, 0] == 0.5
    assert np.allclose(ys[13:17, 0], 0.034 * params.gravity / 4, rtol=0, atol=1e-15)
    assert np.max(tilt(ys)) <= math.radians(10) + 1e-8
    assert acceleration(ys[:, -1:], params)[0, 0] == pytest.approx(
        params.gravity * math.tan(math.radians(10)), abs=1e-9)


def test_ten_instances_with_different_parameters_are_independent(quad_fmu, tmp_path):
    unit = open_unit(quad_fmu.path, tmp_path)
    names = [v.name for v in quadcopter_model().parameters]
    rng = np.random.default_rng(7)
    cases = []  # (instance, params, input, output rows)
    for k in range(10):
        params = QuadcopterParams().with_overrides(
            init_pos=tuple(rng.uniform(-2, 2, 3)), mass=float(rng.uniform(0.027, 0.034)),
            tilt_max=float(rng.uniform(0.2, 0.6)))
        u = (*rng.uniform(-5, 5, 3), float(rng.uniform(-1, 1)))
        inst = Instance(unit, f"cf{k}")
        inst.start(dict(zip(names, params.values())))
        inst.set(dict(zip(INPUTS, u)))
        cases.append((inst, params, u, [inst.get(OUTPUTS)]))
    n = 50  # 0.5 s, stepped interleaved: instance 0..9 at every communication point
    for step in range(n):
        for inst, _, _, rows in cases:
            inst.slave.doStep(step * COMM_STEP, COMM_STEP)  # raises on an FMI error
            rows.append(inst.get(OUTPUTS))
    for inst, params, u, rows in cases:
        # Each equals its own independent reference: no state shared between instances.
        assert np.max(np.abs(np.array(rows).T - reference(u, n * COMM_STEP, params))) < 1e-9
        inst.free()


def test_fmu_state_round_trip_replays_the_same_trajectory(quad_fmu, tmp_path):
    inst = Instance(open_unit(quad_fmu.path, tmp_path), "cf")
    inst.start()
    inst.set(dict(zip(INPUTS, (3.0, -2.0, 1.0, 0.5))))
    for k in range(20):
        inst.slave.doStep(k * COMM_STEP, COMM_STEP)
    snapshot = inst.slave.getFMUstate()
    first = []
    for k in range(20, 40):
        inst.slave.doStep(k * COMM_STEP, COMM_STEP)
        first.append(inst.get(OUTPUTS))
    inst.slave.setFMUstate(snapshot)
    again = []
    for k in range(20, 40):
        inst.slave.doStep(k * COMM_STEP, COMM_STEP)
        again.append(inst.get(OUTPUTS))
    assert first == again  # bit-identical replay from the snapshot
    inst.slave.freeFMUstate(snapshot)
    inst.free()
