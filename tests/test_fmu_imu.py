"""The quadcopter FMU's IMU (imu.acc.*, imu.gyro.*) against independent computations.

* hover: the accelerometer reads (0, 0, g), the gyroscope 0 (analytic, 1e-12);
* a manoeuvre: the specific force equals R^T (a - g_vec) with a from central differences
  of the FMU's own velocity output, and the rate equals the central difference of the
  attitude quaternion (tolerances from the O(h^2) truncation error, stated per test);
* noise: std density / sqrt(h) within 4 standard errors over 20,000 samples, white
  (lag-1 correlation within 4 / sqrt(n)), a function of the seed only, restored exactly
  by fmi2GetFMUstate / fmi2SetFMUstate; a seed that is not an integer is refused.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from fmu_helpers import Instance, open_unit

from niswarm.fmus import build_fmu
from niswarm.models import QuadcopterParams, quadcopter_model

ACC = ("imu.acc.x", "imu.acc.y", "imu.acc.z")
GYRO = ("imu.gyro.x", "imu.gyro.y", "imu.gyro.z")
QUAT = ("q.w", "q.x", "q.y", "q.z")
VEL = ("vel.x", "vel.y", "vel.z")
QUIET = {"imu_acc_noise_density": 0.0, "imu_gyro_noise_density": 0.0}
G = 9.81


@pytest.fixture(scope="module")
def unit(tmp_path_factory):
    out = tmp_path_factory.mktemp("imu_fmu")
    built = build_fmu(quadcopter_model(), out, integration_step=1e-4)
    return open_unit(built.path, out)


def _run(unit, params, n, h, *, command=(0.0, 0.0, 0.0, 0.0), names=ACC + GYRO):
    inst = Instance(unit, "imu")
    inst.start(params)
    inst.set(dict(zip(("a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd"), command)))
    rows = [inst.get(names)]
    for k in range(n):
        inst.slave.doStep(k * h, h)
        rows.append(inst.get(names))
    inst.free()
    return np.array(rows)


def _rotmat(q):
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def test_hover_reads_plus_g_on_z_and_no_rate(unit):
    rows = _run(unit, QUIET, 100, 0.01)
    expected = np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
    assert np.max(np.abs(rows - expected)) < 1e-12


def test_without_drag_the_specific_force_is_the_thrust_along_body_z(unit):
    no_drag = {"drag_xy": 0.0, "drag_z": 0.0}  # the plant's default has RotorPy's drag
    rows = _run(unit, QUIET | no_drag, 100, 0.01, command=(1.0, -0.5, 0.3, 0.2),
                names=ACC + ("thrust.1", "thrust.2", "thrust.3", "thrust.4"))
    p = QuadcopterParams()
    assert np.max(np.abs(rows[:, 0:2])) < 1e-12
    assert np.max(np.abs(rows[:, 2] - rows[:, 3:7].sum(axis=1) / p.mass)) < 1e-12


def test_specific_force_and_rate_equal_finite_differences_of_the_motion(unit):
    h = 1e-3  # communication step; RK4 at 1e-4 inside
    names = ACC + GYRO + VEL + QUAT
    drag = {"drag_xy": 0.26, "drag_z": 0.19}  # so the body-x/y specific force is not 0
    rows = _run(unit, QUIET | drag, 1500, h, command=(1.0, -0.5, 0.3, 0.2), names=names)
    acc, gyro, vel, quat = rows[:, 0:3], rows[:, 3:6], rows[:, 6:9], rows[:, 9:13]
    k = np.arange(200, 1499)  # after the first 0.2 s (fast transient of the inner loop)
    a_fd = (vel[k + 1] - vel[k - 1]) / (2 * h)
    f_fd = np.array([_rotmat(quat[i]).T @ (a + (0.0, 0.0, G)) for i, a in zip(k, a_fd)])
    # central difference: error h^2/6 |a'''|; |a'''| < 10 m/s^5 after 0.2 s -> < 2e-6
    assert np.max(np.abs(acc[k] - f_fd)) < 1e-5
    assert np.min(np.abs(acc[k, 0:2])) > 0.01  # the drag acts along body x and y
    assert np.min(np.abs(quat[k, 1:3])) > 0.01  # the manoeuvre tilts the vehicle
    # rate: q_{k+1} = q_{k-1} (x) exp(omega h) to O(h^3): omega ~ 2 vec(q_{k-1}^* q_{k+1}) / 2h
    w0, v0 = quat[k - 1, 0:1], -quat[k - 1, 1:4]
    w1, v1 = quat[k + 1, 0:1], quat[k + 1, 1:4]
    vec = w0 * v1 + w1 * v0 + np.cross(v0, v1)
    omega_fd = vec / h
    assert np.max(np.abs(gyro[k] - omega_fd)) < 1e-5
    assert np.max(np.abs(gyro[k])) > 0.05


@pytest.mark.parametrize("h", [0.01, 0.005])
def test_noise_has_the_datasheet_density_and_is_white(unit, h):
    p = QuadcopterParams()
    n = 20_000
    rows = _run(unit, {"imu_seed": 12345}, n, h)[1:]
    noise = rows - np.array([0.0, 0.0, G, 0.0, 0.0, 0.0])
    expected = np.array([p.imu_acc_noise_density] * 3 + [p.imu_gyro_noise_density] * 3) / math.sqrt(h)
    std = noise.std(axis=0)
    # the sample std of n Gaussian draws has standard error std / sqrt(2 n)
    assert np.all(np.abs(std / expected - 1.0) < 4.0 / math.sqrt(2 * n))
    assert np.all(np.abs(noise.mean(axis=0)) < 4.0 * expected / math.sqrt(n))
    white = np.array([np.corrcoef(noise[1:, j], noise[:-1, j])[0, 1] for j in range(6)])
    assert np.all(np.abs(white) < 4.0 / math.sqrt(n))
    cross = np.corrcoef(noise.T)[np.triu_indices(6, 1)]
    assert np.all(np.abs(cross) < 4.0 / math.sqrt(n))


def test_noise_is_a_function_of_the_seed(unit):
    a = _run(unit, {"imu_seed": 7}, 200, 0.01)
    b = _run(unit, {"imu_seed": 7}, 200, 0.01)
    c = _run(unit, {"imu_seed": 8}, 200, 0.01)
    assert np.array_equal(a, b)
    assert not np.any(a[1:] == c[1:])
    assert np.array_equal(a[0], [0.0, 0.0, G, 0.0, 0.0, 0.0])  # no sample before the first step


def test_noise_survives_get_and_set_fmu_state(unit):
    inst = Instance(unit, "imu")
    inst.start({"imu_seed": 99})
    inst.set({"a_cmd.x": 0.5})
    h = 0.01
    for k in range(50):
        inst.slave.doStep(k * h, h)
    state = inst.slave.getFMUstate()
    first = []
    for k in range(50, 100):
        inst.slave.doStep(k * h, h)
        first.append(inst.get(ACC + GYRO + ("pos.x",)))
    inst.slave.setFMUstate(state)
    again = []
    for k in range(50, 100):
        inst.slave.doStep(k * h, h)
        again.append(inst.get(ACC + GYRO + ("pos.x",)))
    serial = inst.slave.serializeFMUstate(state)
    inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(serial))
    third = []
    for k in range(50, 100):
        inst.slave.doStep(k * h, h)
        third.append(inst.get(ACC + GYRO + ("pos.x",)))
    inst.slave.freeFMUstate(state)
    inst.free()
    assert np.array_equal(first, again) and np.array_equal(first, third)


def test_a_seed_that_is_not_an_integer_is_refused(unit):
    inst = Instance(unit, "imu")
    inst.slave.setupExperiment(startTime=0.0)
    inst.set({"imu_seed": 1.5})
    inst.slave.enterInitializationMode()
    with pytest.raises(FMICallException):
        inst.slave.exitInitializationMode()
    assert any("'imu_seed' must be an integer" in m for _, m in inst.messages)
    inst.free()
