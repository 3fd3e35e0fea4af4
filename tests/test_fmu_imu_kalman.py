"""The on-board estimator FMU (imu_kalman) alone, through fmpy, on synthetic trajectories.

The trajectories follow the filter's own model (so the Kalman filter is optimal and its
error covariance is known exactly): a known acceleration, an accelerometer bias that
walks, IMU samples with white noise of intensity q_a (variance q_a / h per sample), given
in the body frame of a fixed tilted attitude, and position fixes with std r^1/2.

* fixes every step: the steady a-posteriori error covariance of (p, v, b) per axis equals
  the Riccati solution P+ = P- - P- H^T (H P- H^T + r)^-1 H P- (P- from
  scipy.linalg.solve_discrete_are) within 4 Monte-Carlo standard errors, the standard
  error of a mean of squared errors computed exactly from the error's autocovariance
  C(tau) = A^tau P+ (A = (I - K H) F): Var = (2 / N) sum_tau (1 - |tau|/N) C(tau)^2;
* fixes every 4th step: the same at the fix points against the Riccati solution of the
  4-step system (F^4, sum_j F^j Q F^jT);
* fmi2GetFMUstate / fmi2SetFMUstate (and serialisation): run, save, run, restore, rerun:
  bit-identical;
* the innovation gate drops an outlier (and only it) and leaves the estimate as a step
  without a fix does.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from fmu_helpers import Instance, open_unit

from niswarm.fmus import build_fmu
from niswarm.models import IMU_KALMAN_INPUTS, imu_kalman_model

H_STEP = 0.01
Q_A, Q_B, FIX_STD = 0.05, 1e-3, 0.05
G = 9.81
STATE_OUT = ("pos.x", "pos.y", "pos.z", "vel.x", "vel.y", "vel.z",
             "acc_bias.x", "acc_bias.y", "acc_bias.z")


@pytest.fixture(scope="module")
def unit(tmp_path_factory):
    out = tmp_path_factory.mktemp("imu_kalman_fmu")
    return open_unit(build_fmu(imu_kalman_model(), out).path, out)


def _matrices(h: float) -> tuple[np.ndarray, np.ndarray]:
    f = np.array([[1.0, h, -h * h / 2], [0.0, 1.0, -h], [0.0, 0.0, 1.0]])
    g = np.array([h * h / 2, h, 0.0])
    q = Q_A / h * np.outer(g, g)
    q[2, 2] = Q_B * h
    return f, q


def _riccati(f: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P+, A): steady a-posteriori covariance and the error's transition (I - K H) F."""
    hm, r = np.array([[1.0, 0.0, 0.0]]), FIX_STD**2
    prior = scipy.linalg.solve_discrete_are(f.T, hm.T, q, np.array([[r]]))
    gain = prior[:, :1] / (prior[0, 0] + r)
    post = prior - gain @ hm @ prior
    return post, (np.eye(3) - gain @ hm) @ f


def _standard_error(post: np.ndarray, a: np.ndarray, n: int) -> np.ndarray:
    """Standard error of the mean of n squared errors, per component (p, v, b)."""
    total, c = np.diag(post) ** 2, post.copy()
    for tau in range(1, n):
        c = a @ c
        term = np.diag(c) ** 2
        total = total + 2.0 * (1.0 - tau / n) * term
        if np.all(term < 1e-12 * np.diag(post) ** 2):
            break
    return np.sqrt(2.0 * total / n)


def _rotation(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class Truth:
    """The filter's model driven by a known acceleration, with seeded noise."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.p, self.v = np.array([0.3, -0.2, 1.0]), np.zeros(3)
        self.b = np.array([0.05, -0.03, 0.02])
        q = np.array([0.97, 0.12, -0.18, 0.1])
        self.q = q / np.linalg.norm(q)
        self.rot = _rotation(self.q)

    def inputs(self, k: int, fix: bool) -> list[float]:
        t = k * H_STEP
        self.a = np.array([0.5 * math.sin(0.7 * t), 0.3 * math.cos(0.4 * t), 0.2 * math.sin(t)])
        measured = self.a + self.b + self.rng.normal(0.0, math.sqrt(Q_A / H_STEP), 3)
        f_body = self.rot.T @ (measured + (0.0, 0.0, G))
        z = self.p + self.rng.normal(0.0, FIX_STD, 3)
        return [*f_body, *self.q, *z, 1.0 if fix else 0.0]

    def advance(self) -> None:
        h = H_STEP
        self.p = self.p + h * self.v + h * h / 2 * self.a
        self.v = self.v + h * self.a
        self.b = self.b + self.rng.normal(0.0, math.sqrt(Q_B * h), 3)

    @property
    def state(self) -> np.ndarray:
        return np.concatenate([self.p, self.v, self.b])


def _start(unit) -> Instance:
    inst = Instance(unit, "kf")
    inst.start({"acceleration_psd": Q_A, "bias_psd": Q_B, "fix_std": FIX_STD, "gate": 0.0,
                "init_pos.x": 0.3, "init_pos.y": -0.2, "init_pos.z": 1.0,
                "init_bias_std": 0.1})
    return inst


def _errors(unit, n: int, every: int, seed: int) -> np.ndarray:
    """(fixes, 9) a-posteriori errors (p, v, b per axis) at the fix points."""
    inst, truth = _start(unit), Truth(seed)
    vrs_in, out = inst.vrs(IMU_KALMAN_INPUTS), inst.vrs(STATE_OUT)
    errors = []
    for k in range(n):
        fix = k % every == 0
        inst.slave.setReal(vrs_in, truth.inputs(k, fix))
        if fix:
            errors.append(np.array(inst.slave.getReal(out)) - truth.state)
        inst.slave.doStep(k * H_STEP, H_STEP)
        truth.advance()
    inst.free()
    return np.array(errors)


@pytest.mark.parametrize(("every", "steps"), [(1, 30_000), (4, 40_000)])
def test_steady_error_covariance_equals_the_riccati_solution(unit, every, steps):
    f, q = _matrices(H_STEP)
    f_n, q_n = np.linalg.matrix_power(f, every), np.zeros((3, 3))
    for j in range(every):  # the process noise of the `every` steps between fixes
        fj = np.linalg.matrix_power(f, j)
        q_n = q_n + fj @ q @ fj.T
    post, a = _riccati(f_n, q_n)
    err = _errors(unit, steps, every, seed=2024 + every)
    burn = 3000 // every  # the filter starts from its own P0; 30 s to forget it
    e = err[burn:].reshape(-1, 3, 3)  # (points, component p/v/b, axis)
    measured = (e**2).mean(axis=(0, 2))  # mean over points and the 3 independent axes
    se = _standard_error(post, a, e.shape[0]) / math.sqrt(3)
    expected = np.diag(post)
    assert np.all(np.abs(measured - expected) < 4.0 * se), (measured, expected, se)
    assert np.all(se < 0.15 * expected)  # the test is sharp: a 15 % error would fail it


def test_state_survives_get_and_set_fmu_state(unit):
    inst, truth = _start(unit), Truth(5)
    vrs_in, out = inst.vrs(IMU_KALMAN_INPUTS), inst.vrs(STATE_OUT + ("pos_std.x",))
    inputs = [truth.inputs(k, k % 3 == 0) for k in range(300)]
    for k in range(100):
        inst.slave.setReal(vrs_in, inputs[k])
        inst.slave.doStep(k * H_STEP, H_STEP)
    state = inst.slave.getFMUstate()

    def rest() -> list[list[float]]:
        rows = []
        for k in range(100, 300):
            inst.slave.setReal(vrs_in, inputs[k])
            rows.append(list(inst.slave.getReal(out)))
            inst.slave.doStep(k * H_STEP, H_STEP)
        return rows

    first = rest()
    inst.slave.setFMUstate(state)
    again = rest()
    inst.slave.setFMUstate(inst.slave.deSerializeFMUstate(inst.slave.serializeFMUstate(state)))
    third = rest()
    inst.slave.freeFMUstate(state)
    inst.free()
    assert first == again == third


def test_the_gate_drops_an_outlier_and_only_it(unit):
    def run(gate: float, outlier: float, valid_at_40: bool) -> tuple[list[float], list[float]]:
        inst = Instance(unit, "kf")
        inst.start({"fix_std": FIX_STD, "gate": gate, "acceleration_psd": Q_A,
                    "init_pos.x": 0.3, "init_pos.y": -0.2, "init_pos.z": 1.0})
        truth = Truth(11)
        vrs_in = inst.vrs(IMU_KALMAN_INPUTS)
        flags = []
        for k in range(41):
            row = truth.inputs(k, True)
            if k == 40:
                row[7] += outlier
                row[10] = 1.0 if valid_at_40 else 0.0
            inst.slave.setReal(vrs_in, row)
            flags.append(inst.get(["fix.accepted"])[0])
            if k < 40:
                inst.slave.doStep(k * H_STEP, H_STEP)
                truth.advance()
        estimate = inst.get(STATE_OUT + ("innovation_chi2",))
        inst.free()
        return flags, estimate

    flags, gated = run(16.27, 1.0, True)
    assert flags == [1.0] * 40 + [0.0]
    assert gated[-1] > 100.0  # d^2 of a 1 m outlier against a ~5 cm innovation std
    _, no_fix = run(16.27, 0.0, False)
    assert gated[:9] == no_fix[:9]  # rejected = as if no fix had arrived
    flags_off, taken = run(0.0, 1.0, True)
    assert flags_off[-1] == 1.0 and abs(taken[0] - gated[0]) > 0.1  # without a gate it pulls


def test_fmu_validates_with_no_problems(unit):
    from fmpy.validation import validate_fmu
    assert validate_fmu(str(unit.fmu)) == []
    assert "integration_step" not in unit.vr  # a sampled system: no RK4 sub-step
