"""Lockstep of our Crazyflie EKF (``cf_ekf``) against the firmware's own ``kalman_core``.

The firmware's ``kalman_core.c`` (+ ``mm_distance.c``, ``mm_tdoa.c``,
``outlierFilterTdoa.c``) through its Python bindings ``cffirmware`` (built with SWIG from a
checkout outside this repository: docs/quadcopter.md, "Verification") and our CasADi model
(the ``update``/``output`` functions the FMU is generated from) are fed the same IMU and UWB
sequence, 10 ms step by 10 ms step, each keeping its own state:

* firmware, per step k (nowMs = 10 k + T0): the slots' measurements
  (``kalmanCoreUpdateWithDistance`` or ``kalmanCoreUpdateWithTdoa`` with its outlier
  filter), ``kalmanCoreFinalize``; then ``kalmanCoreAddProcessNoise`` at the 9 loop ticks
  between, ``kalmanCorePredict`` at nowMs + 10 and one more ``kalmanCoreAddProcessNoise``
  (the order of ``estimator_kalman.c``'s 1 kHz task loop);
* ours: ``output(x, u_k)`` then ``x ← update(x, u_k, 0.01)``, u_k the slots' measurements
  and the IMU of step k − 1 (our filter predicts into t_k at t_k with the IMU of the step
  just ended, as the firmware's prediction at nowMs + 10 takes the IMU of the 10 ms before);
  our prior at t_{k+1} is ``update`` with the next IMU and no measurement.

The sequence: a flat-output circle (0.5 m radius, 1 rad/s, yaw 0.2 rad/s, a vertical
wobble: tests/ekf_helpers.py) with IMU noise (0.05 m/s², 0.005 rad/s per sample) and UWB
noise (TWR 0.25 m, TDoA 0.15 m: the firmware's defaults) to 8 anchors in a 6 x 6 x 3 m box,
two of the 8 slots measured per step; the filters start at the origin with the firmware's
default covariance (so the outlier filter opens, converges and closes).  Every input is
rounded to float32 before both sides see it (the firmware's fields are float).

Printed per mode (TWR, TDoA; flying or not): the largest relative difference over the run
of the prior (after each prediction) position, body velocity, quaternion and covariance
(‖Δ‖∞ / ‖firmware‖∞ per block and step), of the corrected estimate, and the counts of
rejected TDoA samples — for our model in double precision (the FMU) and for the same CasADi
expressions generated with ``casadi_real = float`` (compiled in a scratch folder), which
also prints its difference from our double run: the rounding floor the firmware's float32
arithmetic alone gives.

``--precision double`` adds ours against the firmware's filter built in double precision
(``_firmware_double.py``: its sources rewritten at build time into ``--scratch``, never into
this repository), after checking that the same flat interface on the float build gives the
SWIG bindings' values exactly: the difference left is the one of the transcription, without
the firmware's float32 rounding.

Run: ``python benchmarks/ekf_lockstep.py --firmware /path/to/crazyflie-firmware``
(``build/cffirmware.py`` and ``build/_cffirmware*.so`` from ``make cf2_defconfig &&
make bindings_python``); ``--seconds`` sets the length (default 60).
"""

from __future__ import annotations

import argparse
import ctypes
import importlib
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from ekf_helpers import BOX, TDOA_PAIRS, EkfRunner, flat_truth  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _firmware_double import FirmwareLib, build  # noqa: E402

STEP_MS = 10
T0_MS = 5000  # the filter starts 5 s after boot (the outlier filter's first dt is clipped)
FIRMWARE_COMMIT_READ = "2a18fc299d7b48cf094d26c38a79f33dec64b5d7"


def _load(firmware: Path) -> ModuleType:
    sys.path.insert(0, str(firmware / "build"))
    return importlib.import_module("cffirmware")


def _f32(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float32).astype(float)


class Firmware:
    """The firmware's core through its bindings, its arrays read with ctypes."""

    def __init__(self, cf: ModuleType, flying: bool) -> None:
        self.cf, self.flying = cf, flying
        self.data, self.params = cf.kalmanCoreData_t(), cf.kalmanCoreParams_t()
        cf.kalmanCoreDefaultParams(self.params)
        self.outlier = cf.OutlierFilterTdoaState_t()
        cf.outlierFilterTdoaReset(self.outlier)
        cf.kalmanCoreInit(self.data, self.params, T0_MS)
        self.S = np.ctypeslib.as_array((ctypes.c_float * 9).from_address(int(self.data.S)))
        self.q = np.ctypeslib.as_array((ctypes.c_float * 4).from_address(int(self.data.q)))
        self.P = np.ctypeslib.as_array((ctypes.c_float * 81).from_address(int(self.data.P))).reshape(9, 9)

    def _point(self, p) -> object:
        pt = self.cf.vec3_s()
        pt.x, pt.y, pt.z = (float(c) for c in p)
        return pt

    def measure(self, mode: int, z: float, a: np.ndarray, b: np.ndarray, std: float, now: int) -> None:
        if mode == 0:
            d = self.cf.distanceMeasurement_t()
            d.x, d.y, d.z = (float(c) for c in a)
            d.distance, d.stdDev = z, std
            self.cf.kalmanCoreUpdateWithDistance(self.data, d)
        else:
            t = self.cf.tdoaMeasurement_t()
            t.anchorPositionA, t.anchorPositionB = self._point(a), self._point(b)
            t.distanceDiff, t.stdDev = z, std
            self.cf.kalmanCoreUpdateWithTdoa(self.data, t, now, self.outlier)

    def finalize(self) -> None:
        self.cf.kalmanCoreFinalize(self.data)

    def step(self, acc, gyro, now: int) -> None:
        for ms in range(1, STEP_MS):
            self.cf.kalmanCoreAddProcessNoise(self.data, self.params, now + ms)
        a, g = self.cf.Axis3f(), self.cf.Axis3f()
        a.x, a.y, a.z = (float(c) for c in acc)
        g.x, g.y, g.z = (float(c) for c in gyro)
        self.cf.kalmanCorePredict(self.data, self.params, a, g, now + STEP_MS, self.flying)
        self.cf.kalmanCoreAddProcessNoise(self.data, self.params, now + STEP_MS)

    def prior(self) -> dict[str, np.ndarray]:
        return {"pos": self.S[0:3].astype(float), "vel_body": self.S[3:6].astype(float),
                "q": self.q.astype(float), "P": self.P.astype(float)}


class Float32Model:
    """Our model's functions generated by CasADi with ``casadi_real = float`` and compiled
    (gcc) into a scratch folder: the same expressions in single precision, to tell the
    float32 rounding from a difference of the filters."""

    def __init__(self, model, folder: Path) -> None:
        import casadi as ca
        source = folder / "cf_ekf_f32.c"
        cg = ca.CodeGenerator(str(source.name), {"casadi_real": "float", "with_header": False})
        for fun in (model.output, model.update):
            cg.add(fun)
        cg.generate(str(folder) + "/")
        lib = folder / "cf_ekf_f32.so"
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-ffp-contract=off", str(source), "-o",
                        str(lib), "-lm"], check=True)
        self._lib = ctypes.CDLL(str(lib))
        self._names = {"output": model.output.name(), "update": model.update.name()}
        self._sizes = {k: (model.output if k == "output" else model.update) for k in self._names}

    def _call(self, which: str, *args: np.ndarray) -> np.ndarray:
        fun = self._sizes[which]
        name = self._names[which]
        ins = [np.ascontiguousarray(np.ravel(a), dtype=np.float32) for a in args]
        out = np.zeros(fun.numel_out(0), dtype=np.float32)
        sz = [ctypes.c_longlong() for _ in range(4)]
        getattr(self._lib, f"{name}_work")(*(ctypes.byref(z) for z in sz))
        arg = (ctypes.c_void_p * max(sz[0].value, len(ins)))(*(a.ctypes.data for a in ins))
        res = (ctypes.c_void_p * max(sz[1].value, 1))(out.ctypes.data)
        iw = (ctypes.c_longlong * max(sz[2].value, 1))()
        w = np.zeros(max(sz[3].value, 1), dtype=np.float32)
        if getattr(self._lib, name)(arg, res, iw, w.ctypes.data_as(ctypes.c_void_p), 0) != 0:
            raise RuntimeError(f"{name} failed")
        return out.astype(float)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-12))


class _Float32Runner:
    """EkfRunner's output/step on the float32 build (one run)."""

    def __init__(self, ours: EkfRunner, f32: Float32Model) -> None:
        self.ours, self.f32 = ours, f32

    def output(self, x, u):
        y = self.f32._call("output", x, u, self.ours.p)
        return {n: y[k:k + 1] for k, n in enumerate(self.ours.onames)}

    def step(self, x, u, h):
        return self.f32._call("update", x, u, self.ours.p, np.array([h]))[:, None]


def run(make_firmware: Callable[[bool], Firmware], mode: int, seconds: float, seed: int,
        flying: bool, f32: Float32Model | None = None) -> dict[str, float]:
    """Ours against the firmware ``make_firmware(flying)`` returns (the SWIG bindings'
    :class:`Firmware`, or the double build's ``FirmwareLib``): the worst differences."""
    rng = np.random.default_rng(seed)
    std = 0.25 if mode == 0 else 0.15
    ours = EkfRunner(runs=1, params={"flying": 1.0 if flying else 0.0})
    ours.layout(BOX, TDOA_PAIRS, mode, float(np.float32(std)))
    fw = make_firmware(flying)
    x = ours.init()
    side = ours if f32 is None else _Float32Runner(ours, f32)
    x_double = x.copy()  # with f32: our double run beside it (the rounding floor)
    worst = {k: 0.0 for k in ("pos", "vel_body", "q", "P", "pos+", "q+", "floor_pos", "floor_q",
                              "floor_P")}
    rejected = 0
    imu = (np.zeros(3), np.zeros(3))  # ours at t_k: the IMU of [t_{k-1}, t_k] (none at k = 0)
    for k in range(int(round(seconds * 1000 / STEP_MS))):
        now = T0_MS + k * STEP_MS
        truth = flat_truth(k * STEP_MS / 1000)
        acc = _f32(truth["acc"] + 0.05 * rng.standard_normal(3))
        gyro = _f32(truth["gyro"] + 0.005 * rng.standard_normal(3))
        ok = np.array([(k + j) % 4 == 0 for j in range(8)], dtype=float)
        z = np.zeros(8)
        for j in np.flatnonzero(ok):
            a, b = BOX[TDOA_PAIRS[j][0] - 1], BOX[TDOA_PAIRS[j][1] - 1]
            da, db = np.linalg.norm(truth["pos"] - a), np.linalg.norm(truth["pos"] - b)
            z[j] = float(np.float32((da if mode == 0 else db - da) + std * rng.standard_normal()))
            fw.measure(mode, z[j], a, b, float(np.float32(std)), now)
        fw.finalize()
        u = ours.inputs(*imu, z, ok)
        y = side.output(x, u)
        rejected += int(y["rejected"][0])
        worst["pos+"] = max(worst["pos+"], _rel(np.array([y[f"pos.{a}"][0] for a in "xyz"]), fw.S[0:3]))
        worst["q+"] = max(worst["q+"], _rel(np.array([y[f"q.{c}"][0] for c in "wxyz"]), fw.q))
        x = side.step(x, u, STEP_MS / 1000)  # our posterior at t_k
        imu = (acc, gyro)
        # our prior at t_{k+1}: the next point's prediction with this IMU and no measurement
        quiet = ours.inputs(acc, gyro, np.zeros(8), np.zeros(8))
        x_prior = side.step(x, quiet, STEP_MS / 1000)
        if f32 is not None:
            ours.output(x_double, u)
            x_double = ours.step(x_double, u, STEP_MS / 1000)
            double_prior = ours.step(x_double, quiet, STEP_MS / 1000)
            worst["floor_pos"] = max(worst["floor_pos"], _rel(x_prior[0:3, 0], double_prior[0:3, 0]))
            worst["floor_q"] = max(worst["floor_q"], _rel(x_prior[6:10, 0], double_prior[6:10, 0]))
            worst["floor_P"] = max(worst["floor_P"], _rel(ours.covariance(x_prior)[0],
                                                          ours.covariance(double_prior)[0]))
        fw.step(acc, gyro, now)
        prior = fw.prior()
        mine = {"pos": x_prior[0:3, 0], "vel_body": x_prior[3:6, 0], "q": x_prior[6:10, 0],
                "P": ours.covariance(x_prior)[0]}
        for key in ("pos", "vel_body", "q", "P"):
            worst[key] = max(worst[key], _rel(mine[key], prior[key]))
    worst["rejected"] = rejected
    worst["final_pos_error"] = float(np.linalg.norm(x[0:3, 0] - flat_truth(seconds)["pos"]))
    return worst


def shim_check(cf: ModuleType, lib: Path, seconds: float, seed: int) -> float:
    """The largest |Δ| between the SWIG bindings and our interface to the float build (the same
    sequence, both firmwares; 0 when the interface passes every value through unchanged)."""
    worst = 0.0
    for mode in (0, 1):
        rng = np.random.default_rng(seed)
        std = float(np.float32(0.25 if mode == 0 else 0.15))
        swig, ours = Firmware(cf, True), FirmwareLib(lib, True, T0_MS, STEP_MS)
        for k in range(int(round(seconds * 1000 / STEP_MS))):
            now, truth = T0_MS + k * STEP_MS, flat_truth(k * STEP_MS / 1000)
            acc = _f32(truth["acc"] + 0.05 * rng.standard_normal(3))
            gyro = _f32(truth["gyro"] + 0.005 * rng.standard_normal(3))
            for j in range(k % 4, 8, 4):
                a, b = BOX[TDOA_PAIRS[j][0] - 1], BOX[TDOA_PAIRS[j][1] - 1]
                d = np.linalg.norm(truth["pos"] - b) - np.linalg.norm(truth["pos"] - a) \
                    if mode else np.linalg.norm(truth["pos"] - a)
                z = float(np.float32(d + std * rng.standard_normal()))
                for fw in (swig, ours):
                    fw.measure(mode, z, a, b, std, now)
            for fw in (swig, ours):
                fw.finalize()
                fw.step(acc, gyro, now)
            worst = max(worst, *(float(np.max(np.abs(swig.prior()[key] - ours.prior()[key])))
                                 for key in ("pos", "vel_body", "q", "P")))
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--firmware", type=Path, required=True, help="crazyflie-firmware checkout")
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--precision", choices=("float", "double"), default="float",
                        help="double: also against the firmware's filter built in double "
                             "precision (benchmarks/_firmware_double.py)")
    parser.add_argument("--scratch", type=Path, default=None,
                        help="folder for the firmware's double build (default: a temporary one)")
    args = parser.parse_args(argv)
    cf = _load(args.firmware)
    with tempfile.TemporaryDirectory() as scratch:
        folder = args.scratch or Path(scratch)
        folder.mkdir(parents=True, exist_ok=True)
        rows = [("firmware float32", lambda flying: Firmware(cf, flying), "double ", None),
                ("firmware float32", lambda flying: Firmware(cf, flying), "float32",
                 Float32Model(EkfRunner(runs=1).model, folder))]
        if args.precision == "double":
            lib = build(args.firmware, folder, "double")
            check = shim_check(cf, build(args.firmware, folder, "float"), min(args.seconds, 10.0),
                               args.seed)
            print(f"our interface to the firmware's float build against its SWIG bindings: max "
                  f"|diff| {check:.1e} over {min(args.seconds, 10.0):g} s (0: the same values)")
            rows.insert(1, ("firmware double ",
                            lambda flying: FirmwareLib(lib, flying, T0_MS, STEP_MS), "double ", None))
        for against, make, precision, model in rows:
            for mode, name in ((0, "TWR "), (1, "TDoA")):
                for flying in (True, False):
                    _report(against, precision, name, flying, args.seconds,
                            run(make, mode, args.seconds, args.seed, flying, model))
    return 0


def _report(against: str, precision: str, name: str, flying: bool, seconds: float,
            r: dict[str, float]) -> None:
    print(f"{against} vs ours in {precision} {name} flying={int(flying)}: {seconds:g} s, max rel diff prior pos "
          f"{r['pos']:.2e}, vel_body {r['vel_body']:.2e}, q {r['q']:.2e}, P {r['P']:.2e}; "
          f"corrected pos {r['pos+']:.2e}, q {r['q+']:.2e}; rejected {r['rejected']}; "
          f"final |p - truth| {r['final_pos_error']:.3f} m"
          + (f"; ours float32 vs ours double: pos {r['floor_pos']:.2e}, q {r['floor_q']:.2e}, "
             f"P {r['floor_P']:.2e}" if precision == "float32" else ""))


if __name__ == "__main__":
    raise SystemExit(main())
