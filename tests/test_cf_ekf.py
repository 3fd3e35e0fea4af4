"""The Crazyflie EKF (``cf_ekf``): consistency, convergence and the outlier filter.

* NEES / NIS by Monte Carlo (40 seeded runs, 8 s, vectorised over the runs): the truth is
  the quadrotor's flying-mode dynamics in numpy (p, body velocity, q; thrust along body z,
  written here independently of the model), driven by a known IMU and perturbed by the
  firmware's process noise (the covariance the filter adds: 9 loop ticks before the 10 ms
  prediction, 1 after), TWR ranges to 8 anchors with N(0, 0.1²) noise (no gate in the
  firmware's TWR), the filter given at t_k the IMU that drove the truth over [t_{k-1}, t_k]
  (as the firmware predicts); the run-averaged NEES of the posterior at t_k (9 dof) and the run-summed NIS must
  lie within their two-sided 99 % χ² bounds at the check points (all but 2 of 16 allowed
  out: 1 % each would make 0.16 expected) and their grand means within 10 % of 9 and 1.
* From a 10° initial attitude error (about (1, 1, 1)/√3, the filter told 0.2 rad std) on a
  circle with TDoA (std 0.05 m): < 1° after 10 s.
* Noise → 0 (the exact IMU of a flat-output circle at each step's midpoint, TWR std 1e-4 m): position error < 5e-4 m
  and < 0.2 x the error at std 1e-2; attitude error < 0.1°.
* The TDoA outlier filter (outlierFilterTdoa.c): open at start (takes a 1 m outlier),
  closed once converged (refuses it, counted in ``rejected``; takes a good sample).
* The FMU (2 slots, 4 anchors) through fmpy equals the CasADi functions (1e-12).
"""

from __future__ import annotations

import numpy as np
import pytest
from ekf_helpers import BOX, TDOA_PAIRS, EkfRunner, flat_truth, uwb
from fmu_helpers import Instance, open_unit
from scipy.stats import chi2

from niswarm.fmus import build_fmu
from niswarm.models import cf_ekf_inputs, cf_ekf_model, cf_ekf_outputs

G, H = 9.81, 0.01
TICK = 0.001
TWR_PAIRS = tuple((j + 1, j + 1) for j in range(8))


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of (4, n) quaternion columns."""
    w = a[0] * b[0] - np.sum(a[1:] * b[1:], axis=0)
    v = a[0] * b[1:] + b[0] * a[1:] + np.cross(a[1:], b[1:], axis=0)
    return np.vstack([w, v])


def _exp(v: np.ndarray) -> np.ndarray:
    th = np.linalg.norm(v, axis=0)
    safe = np.where(th > 0, th, 1.0)
    return np.vstack([np.cos(th / 2), np.sin(th / 2) * v / safe])


def _rot(q: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices of (4, n) unit quaternions."""
    w, x, y, z = q / np.linalg.norm(q, axis=0)
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)],
                    1)


def _attitude_error(q_est: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """δ (3, n) with q_true = q_est ⊗ exp(δ)."""
    d = _qmul(q_est * np.array([[1.0], [-1.0], [-1.0], [-1.0]]), q_true)
    d = d * np.sign(d[0])
    return 2 * np.arcsin(np.clip(np.linalg.norm(d[1:], axis=0), 0, 1)) * d[1:] / np.maximum(
        np.linalg.norm(d[1:], axis=0), 1e-300)


class _Truth:
    """Flying-mode dynamics with additive process noise, over ``runs`` columns."""

    def __init__(self, rng: np.random.Generator, runs: int, x0: np.ndarray, std0: np.ndarray) -> None:
        self.rng, self.runs = rng, runs
        e = std0[:, None] * rng.standard_normal((9, runs))
        self.p = x0[0:3, :] + e[0:3]
        self.v = x0[3:6, :] + e[3:6]
        self.q = _qmul(x0[6:10, :], _exp(e[6:9]))
        tick_var = np.array([(0.5 * TICK * TICK) ** 2] * 2 + [(1.0 * TICK * TICK) ** 2]
                            + [(0.5 * TICK) ** 2] * 2 + [(1.0 * TICK) ** 2] + [(0.1 * TICK) ** 2] * 3)
        self.tick_std = np.sqrt(tick_var)

    def _noise(self, ticks: int) -> None:
        w = np.sqrt(ticks) * self.tick_std[:, None] * self.rng.standard_normal((9, self.runs))
        self.p, self.v = self.p + w[0:3], self.v + w[3:6]
        self.q = _qmul(self.q, _exp(w[6:9]))

    def step(self, f: float, gyro: np.ndarray) -> None:
        self._noise(9)
        R = _rot(self.q)
        body = self.v * H + np.array([[0.0], [0.0], [f * H * H / 2]])
        self.p = self.p + np.einsum("nij,jn->in", R, body) - np.array([[0.0], [0.0], [G * H * H / 2]])
        g_body = R[:, 2, :].T
        self.v = self.v + H * (np.array([[0.0], [0.0], [f]]) - np.cross(gyro[:, None], self.v, axis=0)
                               - G * g_body)
        q = _qmul(self.q, _exp(np.repeat(gyro[:, None] * H, self.runs, axis=1)))
        self.q = q / np.linalg.norm(q, axis=0)
        self._noise(1)


def _imu(t: float) -> tuple[float, np.ndarray]:
    return (G + 0.3 * np.sin(t), np.array([0.1 * np.sin(0.5 * t), 0.1 * np.cos(0.3 * t), 0.2]))


def test_nees_and_nis_lie_within_their_chi2_bounds():
    runs, steps, std = 40, 800, 0.1
    rng = np.random.default_rng(2026)
    ekf = EkfRunner(runs=runs, params={"init_pos.z": 1.0, "std_init_pos_xy": 0.1,
                                       "std_init_pos_z": 0.1})
    ekf.layout(BOX, TWR_PAIRS, 0, std)
    x = ekf.init()
    std0 = np.sqrt(np.diagonal(ekf.covariance(x)[0]))
    truth = _Truth(rng, runs, x, std0)
    nees_points, nis_points, all_nees, all_nis = [], [], [], []
    nis_sum = np.zeros(runs)
    dof_sum = np.zeros(runs)
    f, gyro = _imu(0.0)  # the IMU of the step before (none before the first point)
    for k in range(steps):
        ok = np.array([(k + j) % 4 == 0 for j in range(8)], dtype=float)
        z = uwb(truth.p.T, BOX, TWR_PAIRS, 0, std, rng) * ok
        u = ekf.inputs(np.tile([0.0, 0.0, f], (runs, 1)), np.tile(gyro, (runs, 1)), z,
                       np.tile(ok, (runs, 1)))
        y = ekf.output(x, u)
        nis_sum += y["nis"]
        dof_sum += y["nis.dof"]
        x = ekf.step(x, u, H)  # the posterior at t_k
        err = np.vstack([truth.p - x[0:3], truth.v - x[3:6], _attitude_error(x[6:10], truth.q)])
        f, gyro = _imu(k * H)
        truth.step(f, gyro)  # to t_{k+1}, with the IMU the filter predicts with at t_{k+1}
        P = ekf.covariance(x)
        nees = np.einsum("in,nij,jn->n", err, np.linalg.inv(P), err)
        all_nees.append(nees.mean())
        if k % 50 == 49:
            nees_points.append(nees.sum())
            nis_points.append((nis_sum.sum(), dof_sum.sum()))
            all_nis.append(nis_sum.sum() / dof_sum.sum())
            nis_sum[:], dof_sum[:] = 0, 0
    lo, hi = chi2.ppf([0.005, 0.995], 9 * runs)
    out_nees = sum(not lo <= n <= hi for n in nees_points)
    out_nis = sum(not chi2.ppf(0.005, d) <= s <= chi2.ppf(0.995, d) for s, d in nis_points)
    assert out_nees <= 2, (out_nees, np.array(nees_points) / runs)
    assert out_nis <= 2, (out_nis, [s / d for s, d in nis_points])
    assert abs(np.mean(all_nees) / 9 - 1) < 0.1
    assert abs(np.mean(all_nis) - 1) < 0.1


def _circle_run(mode: int, std: float, seconds: float, *, att0_deg: float = 0.0,
                att_std: float = 0.01, seed: int = 0) -> tuple[float, float]:
    """(position error [m], attitude error [deg]) at the end of a noise-free-IMU circle."""
    rng = np.random.default_rng(seed)
    pairs = TDOA_PAIRS if mode == 1 else TWR_PAIRS
    ekf = EkfRunner(runs=1)
    ekf.layout(BOX, pairs, mode, std)
    tr = flat_truth(0.0)
    ekf.set({**{f"init_pos.{a}": tr["pos"][i] for i, a in enumerate("xyz")},
             "std_init_pos_xy": 0.01, "std_init_pos_z": 0.01,
             "std_init_att_rp": att_std, "std_init_att_yaw": att_std})
    x = ekf.init()
    axis = np.array([[1.0], [1.0], [1.0]]) / np.sqrt(3)
    x[6:10] = _qmul(tr["q"][:, None], _exp(np.radians(att0_deg) * axis))
    x[3:6, 0] = tr["vel_body"]
    assert np.degrees(np.linalg.norm(_attitude_error(x[6:10], tr["q"][:, None]))) == pytest.approx(
        att0_deg, abs=1e-9)
    for k in range(int(round(seconds / H))):
        tr = flat_truth(k * H)
        mid = flat_truth(max(k - 0.5, 0.0) * H)  # the IMU over [t_{k-1}, t_k]: its mean to O(h^2)
        ok = np.array([(k + j) % 4 == 0 for j in range(8)], dtype=float)
        z = uwb(tr["pos"], BOX, pairs, mode, std, rng) * ok
        u = ekf.inputs(mid["acc"], mid["gyro"], z, ok)
        y = ekf.output(x, u)
        x = ekf.step(x, u, H)
    q = np.array([[y[f"q.{c}"][0]] for c in "wxyz"])
    pos = np.array([y[f"pos.{a}"][0] for a in "xyz"])
    return (float(np.linalg.norm(pos - tr["pos"])),
            float(np.degrees(np.linalg.norm(_attitude_error(q, tr["q"][:, None])))))


def test_attitude_converges_from_a_ten_degree_error():
    _, att = _circle_run(1, 0.05, 10.0, att0_deg=10.0, att_std=0.2)
    assert att < 1.0


def test_noise_to_zero_converges_to_the_truth():
    err_fine, att_fine = _circle_run(0, 1e-4, 8.0)
    err_coarse, _ = _circle_run(0, 1e-2, 8.0)
    assert err_fine < 5e-4
    assert err_fine < 0.2 * err_coarse
    assert att_fine < 0.1


def test_tdoa_outlier_filter_opens_then_closes():
    std = 0.1
    ekf = EkfRunner(runs=1, params={"init_pos.z": 1.0, "std_init_pos_xy": 0.05,
                                    "std_init_pos_z": 0.05})
    ekf.layout(BOX, TDOA_PAIRS, 1, std)
    x = ekf.init()
    pos = np.array([0.0, 0.0, 1.0])
    exact = uwb(pos, BOX, TDOA_PAIRS, 1, 0.0, np.random.default_rng(0))[0]
    hover = ([0.0, 0.0, G], [0.0, 0.0, 0.0])
    one = np.zeros(8)
    one[0] = 1.0
    y = ekf.output(x, ekf.inputs(*hover, exact + one * 1.0, one))
    assert (y["rejected"][0], y["nis.dof"][0]) == (0.0, 1.0)  # open: taken
    for _ in range(100):  # 1 s of exact samples: the integrator passes 270 ms, the filter closes
        u = ekf.inputs(*hover, exact, np.ones(8))
        x = ekf.step(x, u, H)
    y = ekf.output(x, ekf.inputs(*hover, exact + one * 1.0, one))
    assert (y["rejected"][0], y["nis.dof"][0]) == (1.0, 0.0)
    y = ekf.output(x, ekf.inputs(*hover, exact + one * 0.1, one))
    assert (y["rejected"][0], y["nis.dof"][0]) == (0.0, 1.0)


@pytest.fixture(scope="module")
def small_unit(tmp_path_factory):
    out = tmp_path_factory.mktemp("cf_ekf_fmu")
    return open_unit(build_fmu(cf_ekf_model(slots=2, anchors=4), out).path, out)


def test_fmu_equals_the_casadi_functions(small_unit):
    ekf = EkfRunner(slots=2, anchors=4, runs=1)
    anchors = BOX[[0, 2, 5, 7]]
    ekf.layout(anchors, ((1, 2), (3, 4)), 1, 0.15)
    params = dict(zip(ekf.pnames, ekf.p))
    inst = Instance(small_unit, "ekf")
    inst.start({k: v for k, v in params.items() if k.startswith(("anchor.", "uwb."))})
    x = ekf.init()
    rng = np.random.default_rng(5)
    inputs, outputs = cf_ekf_inputs(2), cf_ekf_outputs()
    worst = 0.0
    for k in range(50):
        tr = flat_truth(k * H)
        z = uwb(tr["pos"], anchors, ((1, 2), (3, 4)), 1, 0.15, rng)[0]
        ok = np.array([k % 2, 1 - k % 2], dtype=float)
        u = ekf.inputs(tr["acc"], tr["gyro"], z, ok)
        inst.set(dict(zip(inputs, u[:, 0])))
        got = np.array(inst.get(outputs))
        y = ekf.output(x, u)
        want = np.array([y[n][0] for n in outputs])
        worst = max(worst, float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1.0))))
        inst.slave.doStep(k * H, H)
        x = ekf.step(x, u, H)
    inst.free()
    assert worst < 1e-12
