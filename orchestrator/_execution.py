"""The execution: FMU instances of a system structure, stepped by an algorithm.

Runtime state lives here (slaves, buffers, the step counter); the configuration lives
in the frozen :class:`~niswarm.orchestrator.SystemStructure`.  Observers see every
communication point after the exchange and before the step.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from ._algorithm import Algorithm, SequentialAlgorithm
from ._batch import BatchLibrary, RealBatch, RealCall, StepBatch
from ._slave import FmuError, FmuUnit, Slave
from ._system import SystemStructure

__all__ = ["Execution", "Manipulator", "Observer", "RunStatus", "StatusKind",
           "PLANT_OUTPUTS", "ATTITUDE_OUTPUTS", "THRUST_OUTPUTS"]

PLANT_OUTPUTS = ("pos.x", "pos.y", "pos.z")
ATTITUDE_OUTPUTS = ("q.w", "q.x", "q.y", "q.z")
THRUST_OUTPUTS = ("thrust.1", "thrust.2", "thrust.3", "thrust.4")
PLANT_INPUTS = ("a_cmd.x", "a_cmd.y", "a_cmd.z")
CONTROLLER_INPUTS = ("xi.x", "xi.y", "xi.z")
CONTROLLER_OUTPUTS = ("u.x", "u.y", "u.z")


_CHUNK = 1024  # communication points of h(t), r(t) evaluated at once


class StatusKind(enum.StrEnum):
    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class RunStatus:
    kind: StatusKind
    detail: str = ""
    steps_completed: int = 0

    def __str__(self) -> str:
        return f"{self.kind.value}: {self.detail}" if self.detail else self.kind.value


class Observer(Protocol):
    def on_start(self, ex: "Execution") -> None: ...
    def on_step(self, ex: "Execution", k: int) -> None: ...
    def on_end(self, ex: "Execution", status: RunStatus) -> None: ...


def _initialise(slave: Slave, params: Mapping[str, float], t0: float, t_end: float) -> None:
    """Instantiate, set parameters (every name must exist), initialise."""
    slave.instantiate()
    slave.setup(start_time=t0, stop_time=t_end)
    refs = slave.unit.value_references
    missing = sorted(k for k in params if slave.variable_name(k) not in refs)
    if missing:
        raise FmuError(slave.name, "set parameters", t0,
                       f"{slave.unit.path.name} has no parameter(s) {missing}")
    slave.set_reals(params)
    slave.enter_initialization()
    slave.exit_initialization()


class Manipulator(Protocol):
    """Changes what the master sees or sends at a communication point (noise, faults...)."""

    def on_measure(self, ex: "Execution", k: int) -> None:
        """Called after the plants are read, in order: may replace ``ex.Y_MEASURED``
        (which starts as the true ``ex.Y``) with an array of its own."""


class Execution:
    """Instantiates every slave, then runs ``exchange -> observers -> advance`` per point.

    Arrays of the current communication point (agents group by group):
    ``Y`` (m, 3) positions, ``XI`` (m, 3), ``U`` (m, 3), ``H`` (m, 3), ``R`` (tau, 3),
    ``EXTRA`` (m, n_extra) attitude quaternions (wxyz) and thrusts when the plants have them.
    """

    def __init__(self, structure: SystemStructure, *, workdir: Path,
                 algorithm: Algorithm | None = None,
                 observers: Sequence[Observer] = (),
                 manipulators: Sequence[Manipulator] = ()) -> None:
        self.structure = structure
        self.algorithm = algorithm or SequentialAlgorithm()
        self.observers = tuple(observers)
        self.manipulators = tuple(manipulators)
        self.workdir = workdir
        m, tau = structure.m, len(structure.topology.targets)
        self.Y, self.XI, self.U, self.H = (np.zeros((m, 3)) for _ in range(4))
        self.Y_MEASURED = self.Y  # the same array unless a manipulator measures differently
        self.R = np.zeros((tau, 3))
        self.units: dict[Path, FmuUnit] = {}
        self.plants: list[Slave] = []
        self.controllers: list[Slave] = []
        self.batched = False
        self._chunk_start, self._chunk_b = 0, np.zeros((0, m, 3))
        self._chunk_h, self._chunk_r = np.zeros((0, m, 3)), np.zeros((0, tau, 3))
        self.extras: tuple[str, ...] = ()
        self.EXTRA = np.zeros((m, 0))
        self.k = 0

    # ------------------------------------------------------------------ set-up
    def _unit(self, path: Path) -> FmuUnit:
        if path not in self.units:
            try:
                self.units[path] = FmuUnit.open(path, workdir=self.workdir)
            except (OSError, ValueError) as exc:  # unreadable, unsafe or not FMI 2.0 CS
                raise FmuError(path.name, "open FMU", None, str(exc)) from exc
        return self.units[path]

    def _plant_extras(self) -> tuple[str, ...]:
        """Attitude and thrust outputs, recorded when every plant has them."""
        extras: tuple[str, ...] = ()
        for group in (ATTITUDE_OUTPUTS, THRUST_OUTPUTS):
            if all(all(a.plant.variable_name(p) in self._unit(a.plant.path).value_references
                       for p in group) for a in self.structure.agents):
                extras += group
        return extras

    def instantiate(self) -> None:
        """Start every slave, then group each phase's calls into one batch."""
        s = self.structure
        t_end = s.time(s.n_steps)
        self.extras = self._plant_extras()
        plants, controllers = self.plants, self.controllers  # filled as they start: freed on failure
        for spec in s.agents:
            for slaves, choice, role in ((plants, spec.plant, "plant"),
                                         (controllers, spec.controller, "controller")):
                slave = Slave(self._unit(choice.path), instance_name=f"{spec.name}.{role}",
                              ports=choice.ports)
                slaves.append(slave)
                _initialise(slave, choice.parameters, s.t0, t_end)
        lib = BatchLibrary.build(self.workdir)
        self.batched = lib.compiled
        self._plant_out = RealBatch(lib, RealCall.GET, plants,
                                    [p.block([*PLANT_OUTPUTS, *self.extras]) for p in plants])
        self._plant_in = RealBatch(lib, RealCall.SET, plants, [p.block(PLANT_INPUTS) for p in plants])
        self._ctrl_in = RealBatch(lib, RealCall.SET, controllers,
                                  [c.block(CONTROLLER_INPUTS) for c in controllers])
        self._ctrl_out = RealBatch(lib, RealCall.GET, controllers,
                                   [c.block(CONTROLLER_OUTPUTS) for c in controllers])
        self._step = StepBatch(lib, [x for pair in zip(controllers, plants) for x in pair])

    # ------------------------------------------------------------------ phases used by algorithms
    def read_plants(self) -> None:
        """Y (and EXTRA: attitude, thrusts) from every plant, one batched call."""
        self._plant_out()
        values = self._plant_out.values
        self.Y[:] = values[:, :3]
        self.EXTRA = values[:, 3:]
        if not np.isfinite(self.Y).all():
            bad = int(np.flatnonzero(~np.isfinite(self.Y).all(axis=1))[0])
            raise FmuError(self.plants[bad].name, "fmi2GetReal", self.structure.time(self.k),
                           "position is not finite (NaN or inf)")
        self.Y_MEASURED = self.Y  # each manipulator may replace it, in order
        for manipulator in self.manipulators:
            manipulator.on_measure(self, self.k)

    def write_xi(self) -> None:
        self._ctrl_in.values[:] = self.XI
        self._ctrl_in()

    def read_u(self) -> None:
        self._ctrl_out()
        self.U[:] = self._ctrl_out.values
        if not np.isfinite(self.U).all():
            bad = int(np.flatnonzero(~np.isfinite(self.U).all(axis=1))[0])
            raise FmuError(self.controllers[bad].name, "fmi2GetReal", self.structure.time(self.k),
                           "command u is not finite (NaN or inf)")

    def write_u(self) -> None:
        self._plant_in.values[:] = self.U
        self._plant_in()

    def compute_xi(self, k: int) -> None:
        """xi = L_f (y - h) + L_tau r = L_f y + b_k, with b_k = L_tau r(t_k) - L_f h(t_k)
        precomputed for a chunk of steps (it does not depend on the plants)."""
        j = k - self._chunk_start
        if not 0 <= j < len(self._chunk_b):
            self._load_chunk(k)
            j = 0
        self.H[:] = self._chunk_h[j]
        self.R[:] = self._chunk_r[j]
        np.add(self.structure.L_f @ self.Y_MEASURED, self._chunk_b[j], out=self.XI)

    def _load_chunk(self, k: int) -> None:
        s = self.structure
        ks = np.arange(k, min(k + _CHUNK, s.n_steps + 1))
        t = s.t0 + ks * s.step  # t_k = t0 + k h, from the integer counter
        self._chunk_h, self._chunk_r = s.signals.formation(t), s.signals.targets(t)
        L_f, L_tau = s.L_f, s.L_tau
        self._chunk_b = np.stack([L_tau @ r - L_f @ h for h, r in zip(self._chunk_h, self._chunk_r)])
        self._chunk_start = k

    def step_all(self, k: int) -> None:
        """Every controller and plant from t_k to t_k + h, one batched call."""
        self._step(self.structure.time(k), self.structure.step)

    # ------------------------------------------------------------------ run
    def run(self) -> RunStatus:
        """Run to the end; never raises for FMU errors or Ctrl-C (see the status)."""
        status = RunStatus(StatusKind.COMPLETED, steps_completed=0)
        n = self.structure.n_steps
        try:
            self.instantiate()
            for obs in self.observers:
                obs.on_start(self)
            for k in range(n + 1):
                self.k = k
                self.algorithm.exchange(self, k)
                for obs in self.observers:
                    obs.on_step(self, k)
                if k < n:
                    self.algorithm.advance(self, k)
            status = RunStatus(StatusKind.COMPLETED, steps_completed=n)
        except KeyboardInterrupt:
            status = RunStatus(StatusKind.INTERRUPTED,
                               f"by the user at t = {self.structure.time(self.k):.6g} s", self.k)
        except FmuError as exc:
            status = RunStatus(StatusKind.FAILED, str(exc), self.k)
        except Exception as exc:  # an observer, a manipulator, memory: still save what we have
            status = RunStatus(StatusKind.FAILED, f"{type(exc).__name__} at t = "
                               f"{self.structure.time(self.k):.6g} s: {exc}", self.k)
        finally:
            self._free()
        for obs in self.observers:
            obs.on_end(self, status)
        return status

    def _free(self) -> None:
        for slave in (*self.controllers, *self.plants):
            try:
                slave.terminate()
            except FmuError:
                pass  # the run's status already says what failed; free the instance anyway
            slave.free()
