"""The on-board estimator of every agent: one ``imu_kalman`` FMU instance per agent.

:class:`OnboardEstimator` is a manipulator (it sits between the fixes and the radio) that
owns one instance of the estimator FMU per agent, driven through the FMU adapter
(:class:`~niswarm.orchestrator.master.Slave`).  At communication point k:

1. (k > 0) every instance steps from t_{k-1} to t_k with the inputs of point k - 1 held
   (its prediction with the IMU sample of t_{k-1});
2. it receives the plant's IMU (``imu.acc.*``) and attitude (``q.*``) at t_k, the fix
   (what the manipulators before it made of the true position: noise, outliers) and
   ``fix.valid`` = 1 when k is a multiple of ``fix_every``;
3. its ``pos.*`` (the corrected estimate) is what the agent reports.

The instances start at the first point (t0) with the parameters given per agent, and are
freed by :meth:`close` (the execution calls it when it frees its own slaves).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from niswarm.models import ATTITUDE_OUTPUTS, IMU_KALMAN_INPUTS

from ..master import FmuError, FmuUnit, Measurement, PortBlock, Signal, Slave
from ..results import MetricsContext, StageMetrics

__all__ = ["EstimatorStatistics", "OnboardEstimator"]

IMU_OUTPUTS = ("imu.acc.x", "imu.acc.y", "imu.acc.z")
_OUTPUTS = ("pos.x", "pos.y", "pos.z", "fix.accepted")


class EstimatorStatistics:
    """Fixes given to and accepted by each agent's estimator (``metrics.json["estimator"]``)."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = tuple(names)
        self.fixes = np.zeros(len(names), dtype=np.int64)
        self.accepted = np.zeros(len(names), dtype=np.int64)

    def summary(self) -> dict[str, object]:
        """Totals and per agent: ``fixes``, ``accepted``, ``rejected`` (by the gate)."""
        agents = {n: {"fixes": int(f), "accepted": int(a), "rejected": int(f - a)}
                  for n, f, a in zip(self.names, self.fixes, self.accepted)}
        return {"fixes": int(self.fixes.sum()), "accepted": int(self.accepted.sum()),
                "rejected": int((self.fixes - self.accepted).sum()), "agents": agents}


class OnboardEstimator:
    """One estimator FMU instance per agent (module docstring); a manipulator.

    Args:
        fmu: the estimator FMU (``imu_kalman``).
        workdir: a folder to extract it into.
        names: the agents, in the execution's order (instances are named ``<agent>.estimator``).
        parameters: per agent, the FMU parameters to set (e.g. ``init_pos.x``, ``fix_std``).
        step: the communication step h [s], > 0.
        t_end: the run's end time [s] (the instances' stop time).
        fix_every: a fix arrives at the points k with k % fix_every == 0, >= 1.

    Raises:
        ValueError: on a bad ``step``, ``fix_every`` or a parameter list of another length.
    """

    signal = Signal.MEASURED
    plant_outputs = (*IMU_OUTPUTS, *ATTITUDE_OUTPUTS)

    def __init__(self, *, fmu: Path, workdir: Path, names: Sequence[str],
                 parameters: Sequence[Mapping[str, float]], step: float, t_end: float,
                 fix_every: int = 1) -> None:
        if not step > 0:
            raise ValueError(f"'step' must be > 0 (got {step})")
        if fix_every < 1:
            raise ValueError(f"'fix_every' must be >= 1 (got {fix_every})")
        if len(parameters) != len(names):
            raise ValueError(f"'parameters' must have one mapping per agent ({len(names)}, "
                             f"got {len(parameters)})")
        self.fmu, self.workdir, self.names = Path(fmu), Path(workdir), tuple(names)
        self.parameters = [dict(p) for p in parameters]
        self.step, self.t_end, self.fix_every = step, t_end, fix_every
        self.statistics = EstimatorStatistics(self.names)
        self._slaves: list[Slave] = []
        self._blocks: list[tuple[PortBlock, PortBlock]] = []
        self._t_prev: float | None = None
        self._out = np.zeros((0, 3))
        self._hashes: dict[str, str] = {}

    def _start(self, point: Measurement) -> None:
        try:
            unit = FmuUnit.open(self.fmu, workdir=self.workdir)
        except (OSError, ValueError) as exc:
            raise FmuError(self.fmu.name, "open FMU", point.t, str(exc)) from exc
        self._hashes[str(unit.path)] = unit.sha256
        for name, params in zip(self.names, self.parameters):
            slave = Slave(unit, instance_name=f"{name}.estimator")
            self._slaves.append(slave)  # freed by close(), also after a failure below
            slave.instantiate()
            slave.setup(start_time=point.t, stop_time=self.t_end)
            slave.set_reals(params)
            slave.enter_initialization()
            slave.exit_initialization()
            self._blocks.append((slave.block(IMU_KALMAN_INPUTS), slave.block(_OUTPUTS)))
        self._out = np.zeros((len(self.names), 3))

    def _columns(self, point: Measurement) -> NDArray[np.float64]:
        if point.plant_outputs is None:
            raise ValueError("OnboardEstimator needs the plant outputs in the Measurement "
                             f"({', '.join(self.plant_outputs)})")
        index = [point.plant_output_names.index(n) for n in self.plant_outputs]
        return point.plant_outputs[:, index]

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        if not self._slaves:
            self._start(point)
        elif self._t_prev is not None:
            for slave in self._slaves:
                slave.do_step(self._t_prev, self.step)
        sensors = self._columns(point)
        valid = 1.0 if point.k % self.fix_every == 0 else 0.0
        for i, (slave, (inp, out)) in enumerate(zip(self._slaves, self._blocks)):
            inp.values[:7] = sensors[i]
            inp.values[7:10] = point.measured[i]
            inp.values[10] = valid
            slave.time = point.t
            slave.set_block(inp)
            slave.get_block(out)
            self._out[i] = out.values[:3]
            self.statistics.accepted[i] += int(out.values[3] > 0.5)
        if valid:
            self.statistics.fixes += 1
        self._t_prev = point.t
        return self._out

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``estimator``: fixes given and accepted per agent."""
        return StageMetrics("estimator", self.statistics.summary())

    def fmu_hashes(self) -> dict[str, str]:
        """sha256 of the estimator FMU, by path (once it is open)."""
        return dict(self._hashes)

    def close(self) -> None:
        """Terminate and free every instance (idempotent)."""
        for slave in self._slaves:
            try:
                slave.terminate()
            except FmuError:
                pass  # the run's status says what failed; free the instance anyway
            slave.free()
        self._slaves, self._blocks = [], []
