"""Why flying on the Crazyflie's own EKF cost formation accuracy: controlled experiments.

Every variant flies ``scenarios/exp1_crazyflie.toml`` (stock-firmware Crazyflies, attitude
interface, σ = 20, 100 Hz; ``--scenario exp2_crazyflie``: Experiment 2 with its radio loss,
wind and accelerometer bias, its white fixes and outliers replaced) for ``SECONDS`` with TDoA2
from the default 8-anchor box and ``[estimator] kind = "crazyflie-ekf"`` (the plants fly on the
EKF's estimate), changing one thing at a time:

- ``imu-kalman``: the reference — the TDoA2 fixes multilaterated into ``imu-kalman``
  (fix_std 0.15 m; as ``benchmarks/lps_figures.py``), the plants on their true state;
- ``mean``: the shipped hand-over — the EKF predicts into t_k with the plant's
  ``imu_mean.*``, the firmware's readings averaged over its 10 ms prediction window
  (estimator_kalman.c accumulates every 1 kHz sample and predicts with their mean);
- ``point``: with ``imu.*`` instead, the last 1 kHz reading before t_k;
- ``… + true attitude``: a diagnostic — the controllers get the TRUE attitude at t_k, held
  over the step as an estimate is, the base station still the EKF's position;
- ``… + true state``: a diagnostic — the controllers read the plant's true state at every
  1 ms tick (``est.q`` = 0: the ideal estimator), the base station still the EKF's position;
- ``mean + gyro bias 1 deg/s`` / ``0.02 deg/s``: the gyro the EKF gets biased by
  (1, −1, 0.5) × that (an uncalibrated BMI088 / what the firmware's start-up calibration
  leaves); the plant's controller does not see it.

It prints per variant: the steady RMS ‖e‖ (the second half of the run), the RMS ‖ŷ − y‖ of
what the base station receives (second half); for exp1 the amplitude of the loop's 1 Hz mode
(L_f's largest-eigenvalue mode, horizontal, 0.7–1.4 Hz, from a quarter of the run on) and the
estimate's lag behind the truth there (the cross-spectrum's phase); for the EKF its attitude
error (whole run, from ``metrics.json["crazyflie_ekf"]``), its RMS tilt error in the steady
window, its position and velocity error and NIS, and for exp1 the quasi-static offset the
tilt error predicts — a tilt error δ is a horizontal acceleration error g δ, which the NI loop
(no integrator, u = σ N(0) ξ at DC) balances with ξ = g δ / (σ |N(0)|), i.e.
e = (L_f)⁻¹ g δ / (σ |N(0)|) — with its correlation with the measured error.  ``--sigma S``
flies σ = S instead of 20; ``--margin`` prints instead the largest |pole| above 0.3 Hz of the
linearised sampled loop's largest-eigenvalue mode against a lag of the measured position
(``crazyflie_agent``, N ZOH-discretised), for σ = 20, 15, 10.

Run: ``python benchmarks/ekf_flight.py [seconds] [variant ...] [--scenario S] [--sigma S] [--seed N]``
(default 20 s, every variant; about 40 s of wall time per variant on one idle core: the LPS
stage runs on the Python step loop).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np
from scipy import signal

from niswarm.orchestrator import loads_scenario, run_scenario
from niswarm.orchestrator.stages import FEATURES, CrazyflieEkfHandover, EstimateBuffer, FlyOnEstimate

ROOT = Path(__file__).resolve().parents[1]
EKF = '\n[lps]\nmode = "tdoa2"\n\n[estimator]\nkind = "crazyflie-ekf"\n'
IMU_KALMAN = ('\n[lps]\nmode = "tdoa2"\n\n[estimator]\nkind = "imu-kalman"\nacceleration_psd = 1e-5\n'
              'bias_psd = 1e-6\nfix_std = 0.15\n')  # as benchmarks/lps_figures.py
_POINT = ("imu.acc.x", "imu.acc.y", "imu.acc.z", "imu.gyro.x", "imu.gyro.y", "imu.gyro.z")
_TRUTH = ("pos.x", "pos.y", "pos.z", "vel.x", "vel.y", "vel.z", "q.w", "q.x", "q.y", "q.z")
G = 9.81
STEP = 0.01  # s: the communication step
SIGMA_N0 = 2.0  # σ |N(0)| = 20 × 0.1
# L_f of exp1_crazyflie: the ring cf1-cf2-cf3-cf4 (unit weights) plus the pins of cf1 and cf3
L_F = np.array([[3.0, -1, 0, -1], [-1, 2, -1, 0], [0, -1, 3, -1], [-1, 0, -1, 2]])
# variant: (sensors "point" / "mean", the controllers' attitude "ekf" / "true" / "none"
# (the true state at every tick), the gyro bias the EKF sees [deg/s] per axis)
VARIANTS = {
    "imu-kalman": None,  # the reference: TDoA2 multilaterated, imu-kalman, the plants on their true state
    "point": ("point", "ekf", 0.0),
    "mean": ("mean", "ekf", 0.0),
    "point + true attitude": ("point", "true", 0.0),
    "mean + true attitude": ("mean", "true", 0.0),
    "point + true state": ("point", "none", 0.0),
    "mean + true state": ("mean", "none", 0.0),
    "mean + gyro bias 1 deg/s": ("mean", "ekf", 1.0),
    "mean + gyro bias 0.02 deg/s": ("mean", "ekf", 0.02),
}


def _scenario(name: str, seconds: float, sigma: float | None, extra: str, seed: int = 0) -> str:
    text = (ROOT / "scenarios" / f"{name}.toml").read_text(encoding="utf-8")
    text = text.replace("duration = 40.0", f"duration = {seconds}").replace("\nseed = 0\n", f"\nseed = {seed}\n")
    if sigma is not None:
        text = text.replace("sigma = 20.0", f"sigma = {sigma}")
    if "\n[estimator]" in text:  # exp2_crazyflie: its white fixes and filter make way for TDoA2
        text = text[:text.index("\n[estimator]")]
        text = "\n".join(line for line in text.splitlines()
                         if not line.startswith(("position_noise_std", "outlier_"))) + "\n"
    return text + extra


class _PointHandover(CrazyflieEkfHandover):
    """The hand-over as it was: the plant's last-tick readings ``imu.*`` to the EKF."""

    plant_outputs = (*_POINT, *_TRUTH)


def _handover(sensors: str, attitude: str, bias_deg: float) -> type[CrazyflieEkfHandover]:
    base = _PointHandover if sensors == "point" else CrazyflieEkfHandover
    bias = np.radians([bias_deg, -bias_deg, 0.5 * bias_deg])

    class Variant(base):
        def measure(self, point):  # noqa: ANN001, ANN202
            if bias_deg:  # the gyro the EKF gets, biased (not calibrated away at start-up)
                cols = [point.plant_output_names.index(n) for n in self.plant_outputs[3:6]]
                outputs = np.array(point.plant_outputs)
                outputs[:, cols] += bias
                point = point._replace(plant_outputs=outputs)
            out = super().measure(point)
            if attitude == "ekf":
                return out
            if attitude == "true":  # the true attitude at t_k, held over the step as an estimate
                index = [point.plant_output_names.index(n) for n in _TRUTH[6:]]
                self.buffer.estimate[:, 6:10] = point.plant_outputs[:, index]
            else:  # est.q = 0: the plant's controller reads its true state at every 1 ms tick
                self.buffer.estimate[:] = 0.0
            return out

    return Variant


def _features(sensors: str, attitude: str, bias_deg: float, keep: list) -> list:
    cls = _handover(sensors, attitude, bias_deg)

    def build(c):  # noqa: ANN001, ANN202
        if str(getattr(c.scenario.estimator.kind, "value", "")) != "crazyflie-ekf":
            return None
        buffer = EstimateBuffer(len(c.structure.agent_names), c.structure.n_steps + 1)
        keep.append(buffer)
        return cls(names=c.structure.agent_names, buffer=buffer), FlyOnEstimate(buffer)

    return [dataclasses.replace(f, build=build) if f.name == "crazyflie-ekf" else f for f in FEATURES]


def _tilt_world(errors: np.ndarray, q_true: np.ndarray) -> np.ndarray:
    """(points, m, 2) the world-frame tilt error (about x, y) [rad] from conj(q_true) q_est
    (body frame) and the true attitude."""
    vec = 2.0 * errors[..., 7:10] * np.sign(errors[..., 6:7])
    w, x, y, z = (q_true[..., i] for i in range(4))
    rot = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                    np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                    np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)
    return np.einsum("...ij,...j->...i", rot, vec)[..., :2]


class _Received:
    """Keeps ‖ŷ − y‖² per point and agent (what the base station receives against the truth)."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.pairs: list[tuple[np.ndarray, np.ndarray]] = []  # (y_hat, y) per point

    def on_start(self, event: object) -> None:
        pass

    def on_step(self, event: object) -> None:
        self.rows.append(np.sum((event.y_measured - event.y) ** 2, axis=1))
        self.pairs.append((np.array(event.y_measured), np.array(event.y)))

    def on_end(self, status: object) -> None:
        pass


def _mode_lag(pairs: list, seconds: float) -> str:
    """The estimate's lag behind the truth at the loop's 1 Hz mode: in L_f's largest-eigenvalue
    mode, horizontal, the phase of the cross-spectrum ŷ/y over 0.7–1.4 Hz (second half)."""
    y_hat, y = (np.asarray([p[i] for p in pairs]) for i in (0, 1))
    v = np.linalg.eigh(L_F)[1][:, -1]
    cut = len(y) // 4  # from a quarter of the run (the start's transient left out)
    lags, amps = [], []
    for axis in (0, 1):
        a, b = (np.asarray(s[cut:, :, axis]) @ v for s in (y_hat, y))
        win = np.hanning(len(a))
        fa, fb = np.fft.rfft((a - a.mean()) * win), np.fft.rfft((b - b.mean()) * win)
        freq = np.fft.rfftfreq(len(a), STEP)
        band = (freq > 0.7) & (freq < 1.4)
        ratio = np.sum(fa[band] * np.conj(fb[band])) / np.sum(np.abs(fb[band]) ** 2)
        lags.append(-np.angle(ratio) / (2 * np.pi * freq[band][np.argmax(np.abs(fb[band]))]))
        amps.append(np.sqrt(2 * np.sum(np.abs(fb[band]) ** 2)) / np.sum(win))
    return (f"   1 Hz mode: amplitude RMS {100 * np.sqrt(np.mean(np.square(amps))):.1f} cm, "
            f"estimate lag {1000 * np.mean(lags):.1f} ms")


def run(name: str, seconds: float, scenario: str, sigma: float | None, seed: int = 0) -> None:
    keep: list = []
    received = _Received()
    if VARIANTS[name] is None:
        result = run_scenario(loads_scenario(_scenario(scenario, seconds, sigma, IMU_KALMAN, seed)),
                              observers=[received])
    else:
        result = run_scenario(loads_scenario(_scenario(scenario, seconds, sigma, EKF, seed)),
                              features=_features(*VARIANTS[name], keep), observers=[received])
    rec = result.recording
    half = rec.t >= seconds / 2
    steady = float(np.sqrt(np.mean(np.linalg.norm(rec.e[half], axis=2) ** 2)))
    est = np.asarray(received.rows)
    line = (f"{name:28s} steady RMS |e| {100 * steady:6.2f} cm   RMS |y_hat - y| "
            f"{100 * np.sqrt(np.mean(est[len(est) // 2:])):.2f} cm")
    if scenario == "exp1_crazyflie":
        line += _mode_lag(received.pairs, seconds)
    if not keep:
        print(line, flush=True)
        return
    buffer, err = keep[0], result.metrics["crazyflie_ekf"]["error"]
    q_true = np.asarray(rec.q)[: buffer.errors.shape[1]]
    tilt = _tilt_world(np.swapaxes(buffer.errors, 0, 1)[: len(q_true)], q_true)[half]
    nis = result.metrics["crazyflie_ekf"]["nis_mean"]
    line += (f"   EKF att RMS {err['att_rms_deg']:.2f} max {err['att_max_deg']:.2f} deg   steady tilt RMS "
             f"{np.degrees(np.sqrt(np.mean(tilt ** 2))):.2f} deg   EKF pos RMS / p95 / max "
             f"{100 * err['rms_norm_m']:.2f} / {100 * err['p95_norm_m']:.2f} / {100 * err['max_norm_m']:.2f} cm"
             f"   vel RMS {100 * err['vel_rms_norm_m_s']:.1f} cm/s   NIS {nis:.2f}")
    if scenario == "exp1_crazyflie" and sigma is None:  # the quasi-static offset of the tilt error
        # the controller levels the estimate, so the true thrust axis tilts by −δ: g (−δ_y, δ_x)
        acc = G * np.stack([-tilt[..., 1], tilt[..., 0]], -1)
        pred = np.einsum("ij,tjc->tic", np.linalg.inv(L_F), acc) / SIGMA_N0
        meas = np.asarray(rec.e[half])[..., :2]
        corr = float(np.sum(pred * meas) / np.sqrt(np.sum(pred ** 2) * np.sum(meas ** 2)))
        line += (f"   quasi-static offset RMS {100 * np.sqrt(np.mean(np.sum(pred ** 2, -1))):.2f} cm "
                 f"(corr {corr:+.2f}; measured xy {100 * np.sqrt(np.mean(np.sum(meas ** 2, -1))):.2f} cm)")
    print(line, flush=True)


def _lagged_loop(agent, lam: float, sigma: float, lag_steps: float) -> np.ndarray:  # noqa: ANN001
    """The sampled formation loop of one L_f mode: the agent's linearised step map (x⁺ = Φ x
    + Γ u, y = C x), u_k = σ λ N(z) ŷ_k, N ZOH-discretised, ŷ the position delayed by
    ``lag_steps`` (whole steps as shift states, the fraction as a first-order Thiran
    all-pass); its transition matrix."""
    ad, bd, cd, dd, _ = signal.cont2discrete(signal.tf2ss([-1.0, -1.0], [1.0, 10.0]), STEP, method="zoh")
    n, whole, frac = agent.n_states, int(lag_steps), lag_steps - int(lag_steps)
    nm = whole + (frac > 0)
    size = n + 1 + nm
    y_row = np.zeros(size)  # ŷ as a row over (x, x_c, delay states)
    if nm == 0:
        y_row[:n] = agent.C[0]
    else:
        y_row[n + nm] = 0.0
    a = np.zeros((size, size))
    for i in range(whole):  # shift register: d_0 ← y, d_i ← d_{i-1}
        if i == 0:
            a[n + 1, :n] = agent.C[0]
        else:
            a[n + 1 + i, n + i] = 1.0
    src = np.zeros(size)
    if whole:
        src[n + whole] = 1.0
    else:
        src[:n] = agent.C[0]
    if frac > 0:  # all-pass w = η v + s, s⁺ = (1 − η²) v − η s
        eta, j = (1 - frac) / (1 + frac), n + 1 + whole
        a[j] += (1 - eta ** 2) * src
        a[j, j] -= eta
        y_row = eta * src
        y_row[j] += 1.0
    elif whole:
        y_row = src
    k = sigma * lam
    u_row = k * (dd[0, 0] * y_row)
    u_row[n] += k * cd[0, 0]
    a[:n, :n] += agent.Phi
    a[:n] += agent.Gamma @ u_row[None, :]
    a[n] += bd[0, 0] * y_row
    a[n, n] += ad[0, 0]
    return a


def margin() -> None:
    """The lag the exp1_crazyflie loop's oscillatory modes tolerate, per σ: the largest
    |pole| above 0.3 Hz of L_f's largest-eigenvalue mode against the measurement's lag."""
    from niswarm.models import CrazyflieParams, crazyflie_agent

    lam = float(np.linalg.eigvalsh(L_F)[-1])
    for axis, agent in (("horizontal", crazyflie_agent(CrazyflieParams(setpoint_interface=0.0,
                                                                       base_thrust_trim=254.5)).horizontal),):
        for sigma in (20.0, 15.0, 10.0):
            cells = []
            for lag_ms in (0.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0):
                ev = np.linalg.eigvals(_lagged_loop(agent, lam, sigma, lag_ms / 1000 / STEP))
                freq = np.abs(np.angle(ev)) / (2 * np.pi * STEP)
                osc = ev[freq > 0.3]
                i = int(np.argmax(np.abs(osc)))
                cells.append(f"{lag_ms:4.1f} ms {abs(osc[i]):.5f} ({freq[freq > 0.3][i]:.2f} Hz)")
            print(f"lambda_max {lam:.3f} {axis}, sigma {sigma:g}: |pole| by lag  " + "   ".join(cells))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("seconds", type=float, nargs="?", default=20.0)
    parser.add_argument("variants", nargs="*", help=f"default: all of {list(VARIANTS)}")
    parser.add_argument("--scenario", default="exp1_crazyflie", choices=("exp1_crazyflie", "exp2_crazyflie"))
    parser.add_argument("--sigma", type=float, help="the controller's sigma instead of the scenario's 20")
    parser.add_argument("--seed", type=int, default=0, help="the scenario's seed instead of 0")
    parser.add_argument("--margin", action="store_true", help="print the loop's lag margin and exit")
    args = parser.parse_intermixed_args()
    if args.margin:
        margin()
        return
    print(f"{args.scenario} + TDoA2, {args.seconds:g} s, steady window {args.seconds / 2:g}-{args.seconds:g} s"
          + (f", sigma {args.sigma:g}" if args.sigma is not None else "") + f", seed {args.seed}")
    for name in args.variants or list(VARIANTS):
        run(name, args.seconds, args.scenario, args.sigma, args.seed)


if __name__ == "__main__":
    main()
