"""The FMU adapter: the only code in niswarm that calls FMI functions.

An :class:`FmuUnit` is one FMU file, extracted once (safely: FMUs are untrusted zip
files) and shared by all of its instances.  A :class:`Slave` is one instance.  Names
are resolved to value references once, when a :class:`PortBlock` is made; after that a
communication step costs one ctypes call per block and no Python lists.

Every FMI call goes through :meth:`Slave._check`, the one checkpoint that turns a
status above ``fmi2Warning`` into an :class:`FmuError` naming the instance, the call,
the simulated time and the FMU's last log messages.
"""

from __future__ import annotations

import ctypes
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from fmpy import read_model_description
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2StepFinishedTYPE,
    calloc,
    free,
)

from niswarm.fmus import extract_fmu

__all__ = ["FmuError", "FmuUnit", "PortBlock", "Slave"]

_FMI2_WARNING = 1
_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


class FmuError(RuntimeError):
    """An FMI call failed; ``instance``, ``call`` and ``time`` say where."""

    def __init__(self, instance: str, call: str, time: float | None, detail: str) -> None:
        self.instance, self.call, self.time = instance, call, time
        at = f" at t = {time:.6g} s" if time is not None else ""
        super().__init__(f"{instance}: {call} failed{at}: {detail}")


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


@dataclass(frozen=True, slots=True, eq=False)
class FmuUnit:
    """One extracted FMI 2.0 Co-Simulation FMU, shared by its instances."""

    path: Path
    sha256: str
    unzip_dir: Path
    model_description: object
    value_references: Mapping[str, int]
    causality: Mapping[str, str]

    @classmethod
    def open(cls, path: Path, *, workdir: Path) -> "FmuUnit":
        """Extract ``path`` under ``workdir`` (safely) and read its model description."""
        path = Path(path)
        sha = _sha256(path)
        unzip_dir = extract_fmu(path, workdir / f"{path.stem}-{sha[:12]}")
        md = read_model_description(str(unzip_dir))
        if md.coSimulation is None:
            raise ValueError(f"{path}: not an FMI 2.0 Co-Simulation FMU (no <CoSimulation>)")
        if md.fmiVersion != "2.0":
            raise ValueError(f"{path}: FMI version {md.fmiVersion!r} is not supported (need 2.0)")
        variables = md.modelVariables
        return cls(path, sha, unzip_dir, md,
                   {v.name: v.valueReference for v in variables},
                   {v.name: v.causality for v in variables})

    def references(self, names: Sequence[str]) -> np.ndarray:
        """Value references of ``names``; KeyError lists every unknown name."""
        unknown = [n for n in names if n not in self.value_references]
        if unknown:
            raise KeyError(f"{self.path.name}: no variable(s) {unknown}")
        return np.array([self.value_references[n] for n in names], dtype=np.uint32)


class PortBlock:
    """A fixed list of real variables of one slave, with preallocated buffers.

    ``values`` is a numpy view of the ctypes buffer: write into it, then
    :meth:`Slave.set_block`; or :meth:`Slave.get_block`, then read it.
    """

    __slots__ = ("names", "_vr", "_buffer", "values", "size")

    def __init__(self, names: Sequence[str], references: np.ndarray) -> None:
        self.names = tuple(names)
        self.size = len(self.names)
        self._vr = (ctypes.c_uint32 * self.size)(*references.tolist())
        self._buffer = (ctypes.c_double * self.size)()
        self.values = np.ctypeslib.as_array(self._buffer)


class Slave:
    """One FMU instance. Call order: ``instantiate`` -> ``setup`` -> (set parameters) ->
    ``enter_initialization`` -> ``exit_initialization`` -> per step: ``set_block`` /
    ``get_block`` / ``do_step`` -> ``terminate`` -> ``free``."""

    def __init__(self, unit: FmuUnit, *, instance_name: str, ports: Mapping[str, str] | None = None) -> None:
        self.unit = unit
        self.name = instance_name
        self._ports = dict(ports or {})
        self._messages: list[str] = []
        self.time: float | None = None
        md = unit.model_description
        self._fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(unit.unzip_dir),
                              modelIdentifier=md.coSimulation.modelIdentifier,
                              instanceName=instance_name)
        self._raw = self._fmu._functions  # ctypes functions of the loaded library
        # the per-step calls, bound once (the co-simulation loop is the hottest path)
        self._set_real = self._raw["fmi2SetReal"]
        self._get_real = self._raw["fmi2GetReal"]
        self._do_step = self._raw["fmi2DoStep"]
        self._component = None
        self._callbacks = self._make_callbacks()

    # ------------------------------------------------------------------ the checkpoint
    def check(self, call: str, status: int) -> None:
        """Raise :class:`FmuError` when ``status`` is above fmi2Warning."""
        if status > _FMI2_WARNING:
            log = " | ".join(self._messages[-5:]) or "no message from the FMU"
            raise FmuError(self.name, call, self.time,
                           f"status {_STATUS.get(status, status)}; FMU log: {log}")

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        def logger(env, instance, status, category, message):  # noqa: ANN001
            text = message.decode("utf-8", "replace") if message else ""
            self._messages.append(f"[{_STATUS.get(status, status)}] {text}")
            del self._messages[:-50]

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        callbacks.stepFinished = fmi2StepFinishedTYPE()
        callbacks.componentEnvironment = None
        return callbacks

    # ------------------------------------------------------------------ for batched calls
    def function_address(self, name: str) -> int:
        """Address of this instance's FMI function ``name`` (for ``_batch``)."""
        return ctypes.cast(self._raw[name], ctypes.c_void_p).value or 0

    @property
    def component_address(self) -> int:
        if not self._component:
            raise FmuError(self.name, "batch", self.time, "not instantiated")
        return int(self._component)

    # ------------------------------------------------------------------ names
    def variable_name(self, port: str) -> str:
        """The FMU's variable for a niswarm port (identity unless mapped)."""
        return self._ports.get(port, port)

    def block(self, ports: Sequence[str]) -> PortBlock:
        names = [self.variable_name(p) for p in ports]
        unknown = [f"{p!r}" + (f" (mapped to {n!r})" if n != p else "")
                   for p, n in zip(ports, names) if n not in self.unit.value_references]
        if unknown:
            raise FmuError(self.name, "resolve ports", self.time,
                           f"{self.unit.path.name} has no variable for port(s) {', '.join(unknown)}")
        return PortBlock(ports, self.unit.references(names))

    # ------------------------------------------------------------------ life cycle
    def instantiate(self, *, logging: bool = False) -> None:
        md = self.unit.model_description
        resources = (self.unit.unzip_dir / "resources").as_uri().encode()
        self._component = self._raw["fmi2Instantiate"](
            self.name.encode(), 1, md.guid.encode(), resources,
            ctypes.byref(self._callbacks), 0, 1 if logging else 0)
        if not self._component:
            log = " | ".join(self._messages[-5:]) or "no message"
            raise FmuError(self.name, "fmi2Instantiate", None, log)
        self._fmu.component = self._component

    def setup(self, *, start_time: float, stop_time: float | None = None) -> None:
        self.time = start_time
        self.check("fmi2SetupExperiment", self._raw["fmi2SetupExperiment"](
            self._component, 0, 0.0, start_time, 1 if stop_time is not None else 0,
            stop_time or 0.0))

    def set_reals(self, values: Mapping[str, float]) -> None:
        """Set variables by niswarm port/parameter name (initialisation; not per step)."""
        if not values:
            return
        block = self.block(list(values))
        block.values[:] = [float(v) for v in values.values()]
        self.set_block(block)

    def enter_initialization(self) -> None:
        self.check("fmi2EnterInitializationMode",
                    self._raw["fmi2EnterInitializationMode"](self._component))

    def exit_initialization(self) -> None:
        self.check("fmi2ExitInitializationMode",
                    self._raw["fmi2ExitInitializationMode"](self._component))

    def terminate(self) -> None:
        self.check("fmi2Terminate", self._raw["fmi2Terminate"](self._component))

    def free(self) -> None:
        if self._component:
            self._raw["fmi2FreeInstance"](self._component)
            self._component = None
            self._fmu.freeLibrary()

    # ------------------------------------------------------------------ per step
    def set_block(self, block: PortBlock) -> None:
        self.check("fmi2SetReal", self._set_real(self._component, block._vr, block.size,
                                                  block._buffer))

    def get_block(self, block: PortBlock) -> None:
        self.check("fmi2GetReal", self._get_real(self._component, block._vr, block.size,
                                                  block._buffer))

    def do_step(self, time: float, step: float) -> None:
        self.time = time
        self.check("fmi2DoStep", self._do_step(self._component, time, step, 1))
