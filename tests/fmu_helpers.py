"""Helpers for the FMU tests: build once, drive instances through fmpy by variable name."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

from fmpy import read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    calloc,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
    free,
)

from niswarm.fmus import extract_fmu

__all__ = ["Instance", "open_unit", "Unit"]


class Unit:
    """One extracted FMU: its directory, model description and name -> value reference."""

    def __init__(self, fmu: Path, workdir: Path) -> None:
        self.fmu = Path(fmu)
        self.dir = extract_fmu(self.fmu, Path(workdir) / self.fmu.stem)
        self.md = read_model_description(str(self.dir))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}


def open_unit(fmu: Path, workdir: Path) -> Unit:
    return Unit(fmu, workdir)


class Instance:
    """One FMU instance with a logger that keeps every message (``self.messages``).

    The ctypes callbacks live on the instance so they outlive every call into the FMU.
    """

    def __init__(self, unit: Unit, name: str, *, logging_on: bool = False) -> None:
        self.unit = unit
        self.messages: list[tuple[int, str]] = []

        def _log(_env: object, _inst: bytes, status: int, _cat: bytes, msg: bytes) -> None:
            self.messages.append((status, msg.decode()))

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(_log)
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._cb.stepFinished = fmi2StepFinishedTYPE()
        self._cb.componentEnvironment = None
        self.slave = FMU2Slave(guid=unit.md.guid, unzipDirectory=str(unit.dir),
                               modelIdentifier=unit.md.coSimulation.modelIdentifier,
                               instanceName=name)
        self.slave.instantiate(callbacks=self._cb, loggingOn=logging_on)

    def vrs(self, names: Sequence[str]) -> list[int]:
        return [self.unit.vr[n] for n in names]

    def set(self, values: Mapping[str, float]) -> None:
        if values:
            self.slave.setReal(self.vrs(list(values)), [float(v) for v in values.values()])

    def get(self, names: Sequence[str]) -> list[float]:
        return list(self.slave.getReal(self.vrs(names)))

    def start(self, parameters: Mapping[str, float] | None = None, *, t0: float = 0.0) -> None:
        self.slave.setupExperiment(startTime=t0)
        self.set(parameters or {})
        self.slave.enterInitializationMode()
        self.slave.exitInitializationMode()

    def free(self) -> None:
        self.slave.freeInstance()
