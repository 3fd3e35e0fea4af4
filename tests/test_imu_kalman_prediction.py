"""``[estimator] prediction`` of ``imu-kalman``: ``held`` (the IMU sample at t_{k-1} held
over [t_{k-1}, t_k], in fmi2DoStep) against ``interval`` (the trapezoid of the samples at
t_{k-1} and t_k, in the output at t_k).

* Either FMU equals an independent numpy Kalman filter (per axis F, G, Q of the module
  docstring, its own input rule) to 1e-12 on a known acceleration with a tilted attitude
  and noise-free fixes every 2nd step (the time-varying filter: predictions without and
  with a correction).
* Dead reckoning from the exact state on a(t) = A sin(ωt): the velocity error is the input
  rule's quadrature error; regressed on a(t_k) - a(0) its slope is -h/2 held (a lag of
  half a step: the left Riemann sum) and 0 interval (the trapezoid, exact to O(h²) and
  orthogonal to a over whole periods) — the lag drops by h/2.
* In the loop: the C loop gives the Python path bit for bit with ``interval``; validation
  names ``estimator.prediction`` for an unknown value and for ``interval`` with another
  estimator kind; a sweep over the field gives each case its own rule's FMU.
"""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from ekf_helpers import rotmat
from fmu_helpers import Instance, open_unit
from run_helpers import SCENARIOS, MeasuredPositions, same_run

from niswarm.fmus import build_fmu
from niswarm.models import IMU_KALMAN_INPUTS, ImuKalmanPrediction, imu_kalman_model
from niswarm.orchestrator import LoopPath, loads_scenario, run_scenario, validate_scenario
from niswarm.orchestrator.sweep import load_sweep, plan_sweep

H, G = 0.01, 9.81
Q_A, Q_B, FIX_STD = 0.02, 1e-4, 0.05
P0 = np.array([0.3, -0.2, 1.0])
V0 = np.array([0.1, 0.05, -0.02])
STD0 = (0.1, 0.1, 0.2)  # init_pos_std, init_vel_std, init_bias_std
OUT = ("pos.x", "pos.y", "pos.z", "vel.x", "vel.y", "vel.z", "acc_bias.x", "acc_bias.y", "acc_bias.z",
       "pos_std.x", "pos_std.y", "pos_std.z")
_Q = np.array([0.97, 0.12, -0.18, 0.1]) / np.linalg.norm([0.97, 0.12, -0.18, 0.1])


class Profile:
    """A known world acceleration, its exact velocity and position (integrated by hand)."""

    amp = np.array([0.8, -0.5, 0.3])
    omega = np.array([2 * math.pi, 3.0, 5.0])

    def a(self, t: float) -> np.ndarray:
        return self.amp * np.sin(self.omega * t)

    def v(self, t: float) -> np.ndarray:
        return V0 + self.amp / self.omega * (1.0 - np.cos(self.omega * t))

    def p(self, t: float) -> np.ndarray:
        return P0 + (V0 + self.amp / self.omega) * t - self.amp / self.omega ** 2 * np.sin(self.omega * t)


@pytest.fixture(scope="module", params=list(ImuKalmanPrediction))
def unit(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(f"imu_kalman_{request.param.value}")
    return request.param, open_unit(build_fmu(imu_kalman_model(request.param), out).path, out)


def _start(unit, init_vel: np.ndarray) -> Instance:
    inst = Instance(unit, "kf")
    inst.start({"acceleration_psd": Q_A, "bias_psd": Q_B, "fix_std": FIX_STD, "gate": 0.0,
                "init_pos_std": STD0[0], "init_vel_std": STD0[1], "init_bias_std": STD0[2],
                **{f"init_pos.{a}": v for a, v in zip("xyz", P0)},
                **{f"init_vel.{a}": v for a, v in zip("xyz", init_vel)}})
    return inst


def _inputs(acc: np.ndarray, fix: np.ndarray, valid: bool) -> list[float]:
    f_body = rotmat(_Q).T @ (acc + (0.0, 0.0, G))
    return [*f_body, *_Q, *fix, 1.0 if valid else 0.0]


def _fly(unit, n: int, every: int, init_vel: np.ndarray) -> np.ndarray:
    """(n, 12) the FMU's outputs at t_0..t_{n-1} on :class:`Profile`, exact fixes at the
    points k % every == 0 (every = 0: none)."""
    inst, prof = _start(unit, init_vel), Profile()
    vrs_in, vrs_out = inst.vrs(IMU_KALMAN_INPUTS), inst.vrs(OUT)
    rows = []
    for k in range(n):
        t = k * H
        inst.slave.setReal(vrs_in, _inputs(prof.a(t), prof.p(t), every > 0 and k % every == 0))
        rows.append(inst.slave.getReal(vrs_out))
        inst.slave.doStep(t, H)
    inst.free()
    return np.array(rows)


def _reference(prediction: ImuKalmanPrediction, n: int, every: int) -> np.ndarray:
    """The same filter in numpy, per axis: predict with the rule's input, correct."""
    prof = Profile()
    f = np.array([[1.0, H, -H * H / 2], [0.0, 1.0, -H], [0.0, 0.0, 1.0]])
    g = np.array([H * H / 2, H, 0.0])
    q = Q_A / H * np.outer(g, g)
    q[2, 2] = Q_B * H
    x = [np.array([P0[i], 0.0, 0.0]) for i in range(3)]
    cov = [np.diag(np.square(STD0)) for _ in range(3)]
    rows = []
    for k in range(n):
        t = k * H
        if k > 0:
            a_prev, a_now = prof.a(t - H), prof.a(t)
            acc = a_prev if prediction is ImuKalmanPrediction.HELD else (a_prev + a_now) / 2
            for i in range(3):
                x[i], cov[i] = f @ x[i] + g * acc[i], f @ cov[i] @ f.T + q
        if every and k % every == 0:
            z = prof.p(t)
            for i in range(3):
                s = cov[i][0, 0] + FIX_STD ** 2
                gain = cov[i][:, 0] / s
                x[i] = x[i] + gain * (z[i] - x[i][0])
                cov[i] = cov[i] - np.outer(gain, gain) * s
        rows.append([*(x[i][0] for i in range(3)), *(x[i][1] for i in range(3)),
                     *(x[i][2] for i in range(3)), *(math.sqrt(cov[i][0, 0]) for i in range(3))])
    return np.array(rows)


def test_the_filter_is_the_closed_form_kalman_filter_of_its_input_rule(unit) -> None:
    prediction, fmu = unit
    got, want = _fly(fmu, 400, 2, np.zeros(3)), _reference(prediction, 400, 2)
    assert np.max(np.abs(got - want)) < 1e-12
    other = _reference(ImuKalmanPrediction(({*ImuKalmanPrediction} - {prediction}).pop()), 400, 2)
    assert np.max(np.abs(got - other)) > 1e-6  # the two rules differ measurably


def test_the_interval_rule_removes_the_half_step_lag(unit) -> None:
    """Dead reckoning from the exact state, 10 s (10 periods of the 1 Hz x axis): the
    velocity error against a(t_k) - a(0), per axis, slope -lag."""
    prediction, fmu = unit
    n, prof = 1001, Profile()
    got = _fly(fmu, n, 0, V0)
    t = np.arange(n) * H
    err = got[:, 3:6] - np.array([prof.v(s) for s in t])
    drive = np.array([prof.a(s) for s in t]) - prof.a(0.0)
    lag = -np.sum(err * drive, axis=0) / np.sum(drive * drive, axis=0)
    if prediction is ImuKalmanPrediction.HELD:
        np.testing.assert_allclose(lag, H / 2, rtol=0.02)
    else:
        assert np.max(np.abs(lag)) < 0.02 * H
        # the trapezoid's own error: -(h²/12)(ȧ(t) - ȧ(0)), here at most h² ω A / 6
        assert np.max(np.abs(err)) < 1.01 * np.max(H * H / 6 * prof.omega * prof.amp)


def _quadcopter_run(duration: float, **estimator: object) -> dict:
    """Exp 1 with quadcopters, noisy fixes every 2nd step, the on-board estimator."""
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"] |= {"duration": duration}
    data["plant"] = {"model": "quadcopter"}
    data["measurement"] = {"position_noise_std": 0.05, "fix_every": 2}
    data["estimator"] = {"kind": "imu-kalman", **estimator}
    return data


def test_the_interval_rule_runs_in_c_bit_identical() -> None:
    sc = loads_scenario(_quadcopter_run(2.0, prediction="interval"))
    probes = [MeasuredPositions(), MeasuredPositions()]
    ref = run_scenario(sc, loop=LoopPath.PYTHON, observers=[probes[0]])
    run = run_scenario(sc, observers=[probes[1]])
    assert run.run_info["loop_path"] == "c-block" and ref.completed
    same_run(ref, run)
    assert np.array_equal(np.array(probes[0].rows), np.array(probes[1].rows))
    held = MeasuredPositions()
    run_scenario(loads_scenario(_quadcopter_run(2.0)), observers=[held])  # another filter
    assert not np.array_equal(np.array(held.rows), np.array(probes[0].rows))


@pytest.mark.parametrize(("estimator", "message"), [
    ({"prediction": "trapezoid"}, "interval"),  # the enum's values are listed
    ({"kind": "none", "prediction": "interval"}, "applies to estimator.kind = 'imu-kalman' only"),
])
def test_validation_names_the_prediction(estimator: dict, message: str) -> None:
    problems = validate_scenario(_quadcopter_run(1.0, **estimator))
    assert [p.path for p in problems] == ["estimator.prediction"], problems
    assert message in problems[0].message


def test_a_sweep_builds_one_estimator_fmu_per_prediction(tmp_path) -> None:
    """A sweep over ``estimator.prediction`` gives each case the FMU of its own rule."""
    spec = tmp_path / "pred.toml"
    spec.write_text(f'name = "pred"\nseed = 1\nscenario = "{SCENARIOS / "exp1_crazyflie.toml"}"\n'
                    'combine = "grid"\n[overrides]\n"simulation.duration" = 1.0\n'
                    '"estimator.kind" = "imu-kalman"\n"estimator.fix_std" = 0.1\n'
                    '[[axes]]\npath = "estimator.prediction"\nvalues = ["held", "interval", "held"]\n')
    (tmp_path / "out").mkdir()
    plan = plan_sweep(load_sweep(spec), tmp_path / "out")
    names = [case.estimator.model_name for case in plan.store.cases]
    assert names == ["imu_kalman", "imu_kalman_interval", "imu_kalman"]
