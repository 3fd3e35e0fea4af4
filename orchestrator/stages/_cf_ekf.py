"""The hand-over to every agent's Crazyflie EKF (a ``cf_ekf`` FMU instance) and back.

``[estimator] kind = "crazyflie-ekf"``: each agent's estimator slave is the firmware's
error-state EKF (:func:`niswarm.models.cf_ekf_model`), stepped with the other slaves.
Two stages, one feature:

* :class:`CrazyflieEkfHandover` (MEASURED, role ``"estimator"``): at point k it writes the
  plant's IMU averaged over the step just ended (``imu_mean.acc.*``, ``imu_mean.gyro.*``: the
  firmware's readings over its 10 ms prediction interval, what its EKF predicts with at the
  interval's end) to the estimator's ``imu.acc.*``, ``imu.gyro.*`` (the UWB slots
  ``uwb.z.*`` / ``uwb.ok.*`` are the measurement generator's to write, before it), reads
  the corrected estimate ``pos.*``, ``vel.*``, ``q.*`` and the counts ``nis``, ``nis.dof``,
  ``rejected``; ``pos.*`` is what the agent reports, and the estimate (10 values) is kept
  in an :class:`EstimateBuffer`, with the estimation error against the plant's true
  ``pos.*``, ``vel.*``, ``q.*`` at the same point (per point: the position and velocity
  differences and the rotation from the true to the estimated attitude, ``conj(q) * q_est``);
* :class:`FlyOnEstimate` (PLANT_INPUTS): writes that estimate to the plant's ``est.*``
  inputs at the same point, held over the step; the plant flies on it when its
  ``state_estimate`` parameter is 1 (the structure sets it for this estimator kind), as
  the firmware's controller flies on ``kalmanCoreExternalizeState``'s state.

In the C loop the same hand-over is ``c/stage_cf_ekf.c`` (the same FMI calls per instance,
the same sums in the same arrays), so both paths are bit-identical.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..master import Measurement, NativeContext, NativeKernel, PortBlock, Signal, Slave
from ..master.native import LoopFailure, LoopPhase
from ..results import MetricsContext, StageMetrics
from ._slave_kernel import SlavePorts, failed_call_check

__all__ = ["CrazyflieEkfHandover", "EstimateBuffer", "FlyOnEstimate", "EKF_SENSOR_INPUTS",
           "EKF_ESTIMATE_OUTPUTS", "PLANT_ESTIMATE_INPUTS", "PLANT_SENSOR_OUTPUTS"]

_AXES = ("x", "y", "z")
EKF_SENSOR_INPUTS = (*(f"imu.acc.{a}" for a in _AXES), *(f"imu.gyro.{a}" for a in _AXES))
# the plant's IMU averaged over the firmware's 10 ms prediction window (what the firmware's EKF
# predicts with), in EKF_SENSOR_INPUTS order
PLANT_SENSOR_OUTPUTS = tuple(n.replace("imu.", "imu_mean.", 1) for n in EKF_SENSOR_INPUTS)
EKF_ESTIMATE_OUTPUTS = (*(f"pos.{a}" for a in _AXES), *(f"vel.{a}" for a in _AXES),
                        "q.w", "q.x", "q.y", "q.z")
_OUTPUTS = (*EKF_ESTIMATE_OUTPUTS, "nis", "nis.dof", "rejected")
_TRUTH = EKF_ESTIMATE_OUTPUTS  # the crazyflie plant's true pos.*, vel.*, q.* have the same names
_ERRORS = 10  # per point: e_pos (3), e_vel (3), conj(q_true) * q_est (4)
PLANT_ESTIMATE_INPUTS = tuple(f"est.{n}" for n in EKF_ESTIMATE_OUTPUTS)
_BEFORE_MEASURE = (LoopPhase.DO_STEP, LoopPhase.GET_Y, LoopPhase.Y_CHECK)  # in a point's order


class _HandoverState(ctypes.Structure):  # nsw_cf_ekf_state in c/stage_cf_ekf.c
    _fields_ = [("sensors", SlavePorts), ("inputs", SlavePorts), ("outputs", SlavePorts),
                ("estimate", ctypes.c_void_p), ("sums", ctypes.c_void_p),
                ("last_k", ctypes.c_void_p), ("last_before", ctypes.c_void_p),
                ("failed", ctypes.c_void_p), ("errors", ctypes.c_void_p),
                ("recorded", ctypes.c_void_p), ("points", ctypes.c_int64)]


class _FlyState(ctypes.Structure):  # nsw_fly_state in c/stage_cf_ekf.c
    _fields_ = [("fns", ctypes.c_void_p), ("comps", ctypes.c_void_p), ("vrs", ctypes.c_void_p),
                ("size", ctypes.c_size_t), ("estimate", ctypes.c_void_p)]


class EstimateBuffer:
    """Every agent's latest estimate (m, 10: pos, vel, q), sums (m, 3: nis, dof, rejected)
    and estimation error per point (``errors`` (m, points, 10): pos - true pos [m], vel -
    true vel [m/s], conj(true q) * q; ``recorded`` (m, points): 1 where measured), shared
    by the two stages and their C kernels.

    Args:
        m: the agents; points: the communication points ``k = 0 .. points - 1`` recorded
            (a point outside is measured, not recorded).
    """

    def __init__(self, m: int, points: int = 0) -> None:
        if points < 0:
            raise ValueError(f"'points' must be >= 0 (got {points})")
        self.estimate = np.zeros((m, len(EKF_ESTIMATE_OUTPUTS)))
        self.sums = np.zeros((m, 3))
        self.last_k = np.zeros(m, dtype=np.int64)  # the latest point summed per agent
        self.last_before = np.zeros((m, 3))  # the sums before it (restored, not subtracted)
        self.errors = np.zeros((m, points, _ERRORS))
        self.recorded = np.zeros((m, points), dtype=np.int8)
        self.reset()

    def reset(self) -> None:
        """The start of a run: no estimate yet (q = 1), nothing summed or recorded."""
        self.estimate[:] = 0.0
        self.estimate[:, 6] = 1.0
        self.sums[:] = 0.0
        self.last_k[:] = -1
        self.last_before[:] = 0.0
        self.errors[:] = 0.0
        self.recorded[:] = 0

    def record(self, i: int, k: int, estimate: NDArray[np.float64], true: NDArray[np.float64]) -> None:
        """Agent ``i``'s error at point ``k`` (estimate, true: pos, vel, q), as the kernel
        computes it (the same operations in the same order)."""
        if not 0 <= k < self.recorded.shape[1]:
            return
        e = self.errors[i, k]
        for c in range(6):
            e[c] = estimate[c] - true[c]
        tw, tx, ty, tz = (float(v) for v in true[6:10])
        ew, ex, ey, ez = (float(v) for v in estimate[6:10])
        e[6] = tw * ew + tx * ex + ty * ey + tz * ez
        e[7] = tw * ex - ew * tx - ty * ez + tz * ey
        e[8] = tw * ey - ew * ty - tz * ex + tx * ez
        e[9] = tw * ez - ew * tz - tx * ey + ty * ex
        self.recorded[i, k] = 1

    def add(self, i: int, k: int, values: NDArray[np.float64]) -> None:
        """Agent ``i``'s point ``k`` added ``values`` (nis, dof, rejected), as the kernel does."""
        self.last_before[i] = self.sums[i]
        self.sums[i] += values
        self.last_k[i] = k


class CrazyflieEkfHandover:
    """The MEASURED hand-over between each agent's plant and its ``cf_ekf`` slave (module
    docstring).

    Args:
        names: the agents, in the execution's order.
        buffer: where the estimates go (shared with :class:`FlyOnEstimate`).
    """

    signal = Signal.MEASURED
    role = "estimator"
    plant_outputs = (*PLANT_SENSOR_OUTPUTS, *_TRUTH)  # the IMU step means, then the truth

    def __init__(self, *, names: Sequence[str], buffer: EstimateBuffer) -> None:
        self.names, self.buffer = tuple(names), buffer
        self._slaves: tuple[Slave, ...] = ()
        self._blocks: list[tuple[PortBlock, PortBlock]] = []
        self._out = np.zeros((len(self.names), 3))

    def attach(self, slaves: Sequence[Slave]) -> None:
        """The agents' estimator instances, one per agent in ``names`` order; the sums
        start again."""
        if len(slaves) != len(self.names):
            raise ValueError(f"'slaves' must have one estimator per agent ({len(self.names)}, "
                             f"got {len(slaves)})")
        self._slaves = tuple(slaves)
        self._blocks = [(s.block(EKF_SENSOR_INPUTS), s.block(_OUTPUTS)) for s in self._slaves]
        self.buffer.reset()

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if not self._slaves:
            raise RuntimeError("CrazyflieEkfHandover has no estimator slaves: the execution "
                               "attaches them ([estimator] kind = \"crazyflie-ekf\")")
        if point.plant_outputs is None:
            raise ValueError("CrazyflieEkfHandover needs the plant outputs in the Measurement "
                             f"({', '.join(self.plant_outputs)})")
        index = [point.plant_output_names.index(n) for n in self.plant_outputs]
        columns = point.plant_outputs[:, index]
        n = len(EKF_SENSOR_INPUTS)
        for i, (slave, (inp, out)) in enumerate(zip(self._slaves, self._blocks)):
            inp.values[:] = columns[i, :n]
            slave.time = point.t
            slave.set_block(inp)
            slave.get_block(out)
            self.buffer.estimate[i] = out.values[:10]
            self.buffer.add(i, point.k, out.values[10:13])
            self.buffer.record(i, point.k, out.values[:10], columns[i, n:])
            self._out[i] = out.values[:3]
        return self._out

    def native(self, context: NativeContext) -> NativeKernel | None:
        """The hand-over as a C kernel (None for a subclass, or before :meth:`attach`)."""
        fn = context.kernel("nsw_stage_cf_ekf")
        if type(self) is not CrazyflieEkfHandover or fn is None or not self._slaves:
            return None
        ports = (context.plant_ports(self.plant_outputs, write=False),
                 context.role_ports(self.role, EKF_SENSOR_INPUTS, write=True),
                 context.role_ports(self.role, _OUTPUTS, write=False))
        failed = np.zeros(len(self.names), dtype=np.int32)
        b = self.buffer
        state = _HandoverState(*(SlavePorts(p.fns, p.comps, p.vrs) for p in ports),
                               *(a.ctypes.data for a in (b.estimate, b.sums, b.last_k, b.last_before,
                                                         failed, b.errors, b.recorded)),
                               b.recorded.shape[1])

        return NativeKernel(fn, ctypes.addressof(state), check=failed_call_check(self._slaves, failed),
                            stopped=self._undo,
                            keep=(state, ports, failed, self.buffer))

    def _undo(self, failure: LoopFailure) -> None:
        """After a C call stopped at ``failure``: restore the sums before the points the
        reference path would not have measured (as OnboardEstimator._undo: those after the
        failing point; at it, all after a failure before the measurement, the agents after
        the failing one after a failing measurement)."""
        k = failure.k + 1 if failure.phase is LoopPhase.DO_STEP else failure.k
        b = self.buffer
        for i in range(len(self.names)):
            last = int(b.last_k[i])
            if last > k or (last == k and (failure.phase in _BEFORE_MEASURE or (
                    failure.phase is LoopPhase.MEASURE and i > failure.index))):
                b.sums[i] = b.last_before[i]
                if 0 <= last < b.recorded.shape[1]:
                    b.recorded[i, last] = 0
                b.last_k[i] = -1

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``crazyflie_ekf``: per agent and in total the UWB updates used, their summed NIS
        and its mean per update (1 for a consistent filter), the rejected samples, and the
        estimation error over the points measured (:func:`_estimation_error`)."""
        b = self.buffer
        mask = b.recorded.astype(bool)
        agents = {n: {**_counts(*b.sums[i]), "error": _estimation_error(b.errors[i][mask[i]])}
                  for i, n in enumerate(self.names)}
        return StageMetrics("crazyflie_ekf", {**_counts(*b.sums.sum(axis=0)),
                                              "error": _estimation_error(b.errors[mask]),
                                              "agents": agents})


def _counts(nis: float, dof: float, rejected: float) -> dict[str, float | int]:
    return {"updates": int(dof), "rejected": int(rejected), "nis_sum": float(nis),
            "nis_mean": float(nis / dof) if dof > 0 else 0.0}


def _attitude_error_deg(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """The rotation angle [deg] of the quaternions ``q`` (n, 4: w, x, y, z; sign-free)."""
    return np.degrees(2.0 * np.arctan2(np.linalg.norm(q[:, 1:], axis=1), np.abs(q[:, 0])))


def _estimation_error(rows: NDArray[np.float64]) -> dict[str, object] | None:
    """The error statistics of ``rows`` (n, 10: e_pos [m], e_vel [m/s], conj(q_true) *
    q_est): position RMS per axis and of the norm, p95 and max of the norm [m]; velocity
    RMS of the norm [m/s]; attitude RMS and max of the rotation angle [deg]. None: no row."""
    if len(rows) == 0:
        return None
    pos = np.linalg.norm(rows[:, :3], axis=1)
    vel = np.linalg.norm(rows[:, 3:6], axis=1)
    angle = _attitude_error_deg(rows[:, 6:10])
    return {"points": len(rows), "rms_m": np.sqrt(np.mean(rows[:, :3] ** 2, axis=0)).tolist(),
            "rms_norm_m": float(np.sqrt(np.mean(pos**2))), "p95_norm_m": float(np.percentile(pos, 95)),
            "max_norm_m": float(pos.max()), "vel_rms_norm_m_s": float(np.sqrt(np.mean(vel**2))),
            "att_rms_deg": float(np.sqrt(np.mean(angle**2))), "att_max_deg": float(angle.max())}


class FlyOnEstimate:
    """The PLANT_INPUTS stage writing each agent's latest estimate to its plant's ``est.*``
    inputs (module docstring)."""

    signal = Signal.PLANT_INPUTS
    inputs = PLANT_ESTIMATE_INPUTS

    def __init__(self, buffer: EstimateBuffer) -> None:
        self.buffer = buffer

    def plant_inputs(self, k: int) -> NDArray[np.float64]:
        """(m, 10) the estimate the hand-over read at point ``k``."""
        return self.buffer.estimate

    def native(self, context: NativeContext) -> NativeKernel | None:
        """This stage as a C kernel (None for a subclass)."""
        fn = context.kernel("nsw_stage_fly_on_estimate")
        if type(self) is not FlyOnEstimate or fn is None:
            return None
        ports = context.plant_ports(self.inputs, write=True)
        state = _FlyState(ports.fns, ports.comps, ports.vrs, ports.size,
                          self.buffer.estimate.ctypes.data)
        return NativeKernel(fn, ctypes.addressof(state), keep=(state, ports, self.buffer))
