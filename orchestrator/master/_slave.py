"""The FMU adapter: the only code in niswarm that calls FMI functions.

An :class:`FmuUnit` is one FMU file, extracted once (safely: FMUs are untrusted zip
files) and shared by all of its instances.  A :class:`Slave` is one instance.  Names
are resolved to value references once per unit and name list (the blocks of every instance
share the array); after that a communication step costs one ctypes call per block and no
Python lists.

Every FMI call goes through :meth:`Slave.check`, the one checkpoint that turns a
status above ``fmi2Warning`` into an :class:`FmuError` naming the instance, the call,
the simulated time and the FMU's last log messages.  The C functions are called through
niswarm's own binding (``_fmi2.py``); fmpy only parses the model description (through
:func:`niswarm.fmus.load_model_description`, which also refuses a modelIdentifier that is
not a plain file name before any library is loaded).  FMI 3.0 Co-Simulation FMUs go through
``_fmi3.py``, whose instances have the same interface (FMI 2.0 shaped per-step calls).
"""

from __future__ import annotations

import ctypes
import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from niswarm.fmus import FMI2_AND_3, extract_fmu, load_model_description

from ._fmi2 import Fmi2Instance, Fmi2InstantiateError, Fmi2Library, status_name
from ._fmi3 import ArrayElements, Fmi3Instance, Fmi3Library

__all__ = ["FmuError", "FmuUnit", "PortBlock", "Slave"]

_FMI2_WARNING = 1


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
    """One extracted FMI 2.0 or FMI 3.0 Co-Simulation FMU, shared by its instances.

    ``library`` is its binary, loaded while at least one instance exists.
    """

    path: Path
    sha256: str
    unzip_dir: Path
    model_description: object
    value_references: Mapping[str, int]
    causality: Mapping[str, str]
    library: Fmi2Library | Fmi3Library
    # resolved name lists (tuple of FMU names -> ctypes value-reference array, shared by every
    # block of every instance: FMI only reads it) and the resources URI: set-up of a large
    # swarm resolves the same few lists once per unit, not once per instance
    _resolved: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def resource_uri(self) -> str:
        """``file://`` URI of the extracted ``resources`` folder (computed once)."""
        uri = self._resolved.get("resources")
        if uri is None:
            uri = self._resolved["resources"] = (self.unzip_dir / "resources").as_uri()
        return uri

    def reference_array(self, names: Sequence[str]) -> ctypes.Array:
        """The value references of ``names`` as one ctypes ``uint32`` array, made once per
        name list and shared (read-only); KeyError lists every unknown name."""
        key = tuple(names)
        array = self._resolved.get(key)
        if array is None:
            refs = self.references(key)
            array = self._resolved[key] = (ctypes.c_uint32 * len(key))(*refs.tolist())
        return array

    @classmethod
    def open(cls, path: Path, *, workdir: Path) -> FmuUnit:
        """Extract ``path`` under ``workdir`` (safely) and read its model description.

        Raises:
            ValueError: unsafe archive, not FMI 2.0 / 3.0 Co-Simulation, a modelIdentifier that is
                not a plain file name, or no binary for this platform.
            OSError: unreadable file.
        """
        path = Path(path)
        sha = _sha256(path)
        unzip_dir = extract_fmu(path, workdir / f"{path.stem}-{sha[:12]}")
        md = load_model_description((unzip_dir / "modelDescription.xml").read_bytes(),
                                    fmi_versions=FMI2_AND_3)
        if md.coSimulation is None:
            raise ValueError(f"{path}: not a Co-Simulation FMU (no <CoSimulation>)")
        variables = md.modelVariables
        refs = {v.name: v.valueReference for v in variables}
        causality = {v.name: v.causality for v in variables}
        library: Fmi2Library | Fmi3Library
        if md.fmiVersion == "2.0":
            library = Fmi2Library.for_fmu(unzip_dir, md.coSimulation.modelIdentifier)
        else:  # array elements (``position[1]``) are variables too, through the call shim
            elements = ArrayElements.of(variables)
            refs |= elements.names
            causality |= elements.causality
            library = Fmi3Library.for_fmu(unzip_dir, md.coSimulation.modelIdentifier, elements)
        return cls(path, sha, unzip_dir, md, refs, causality, library)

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

    def __init__(self, names: Sequence[str], references: np.ndarray | ctypes.Array) -> None:
        self.names = tuple(names)
        self.size = len(self.names)
        # a ctypes array (FmuUnit.reference_array) is shared as it is: FMI only reads it
        self._vr = ((ctypes.c_uint32 * self.size)(*references.tolist())
                    if isinstance(references, np.ndarray) else references)
        self._buffer = (ctypes.c_double * self.size)()
        self.values = np.frombuffer(self._buffer, dtype=np.float64)



def resolve_block(unit: FmuUnit, ports: Sequence[str], names: Sequence[str], *, instance: str,
                  time: float | None) -> PortBlock:
    """The :class:`PortBlock` of ``ports`` (niswarm names) mapped to the FMU's ``names``;
    :class:`FmuError` naming every port the FMU has no variable for."""
    known = unit._resolved.get(tuple(names))
    if known is not None:  # resolved before (by any instance of the unit)
        return PortBlock(ports, known)
    unknown = [f"{p!r}" + (f" (mapped to {n!r})" if n != p else "")
               for p, n in zip(ports, names) if n not in unit.value_references]
    if unknown:
        raise FmuError(instance, "resolve ports", time,
                       f"{unit.path.name} has no variable for port(s) {', '.join(unknown)}")
    return PortBlock(ports, unit.reference_array(names))

class Slave:
    """One FMU instance. Call order: ``instantiate`` -> ``setup`` -> (set parameters) ->
    ``enter_initialization`` -> ``exit_initialization`` -> per step: ``set_block`` /
    ``get_block`` / ``do_step`` -> ``terminate`` -> ``free``."""

    def __init__(self, unit: FmuUnit, *, instance_name: str, ports: Mapping[str, str] | None = None,
                 memory: object | None = None) -> None:
        self.unit = unit
        self.name = instance_name
        self._ports = dict(ports or {})
        self._memory = memory  # an InstanceArena for the first instantiation (FMI 2), or None
        self.time: float | None = None
        self._fmi: Fmi2Instance | Fmi3Instance | None = None
        self._component: int | None = None
        self._set_real = self._get_real = self._do_step = self._unavailable

    @property
    def in_process(self) -> bool:
        """True: the instance lives in niswarm's process (:class:`SlaveProtocol`)."""
        return True

    # ------------------------------------------------------------------ the checkpoint
    def check(self, call: str, status: int) -> None:
        """Raise :class:`FmuError` when ``status`` is above fmi2Warning."""
        if status > _FMI2_WARNING:
            messages = self._fmi.messages if self._fmi is not None else []
            log = " | ".join(messages[-5:]) or "no message from the FMU"
            raise FmuError(self.name, call, self.time,
                           f"status {status_name(status)}; FMU log: {log}")

    # ------------------------------------------------------------------ for batched calls
    def function_address(self, name: str) -> int:
        """Address of this instance's FMI function ``name`` (for ``_batch``)."""
        return self._instance("batch").function_address(name)

    @property
    def component_address(self) -> int:
        if not self._component:
            raise FmuError(self.name, "batch", self.time, "not instantiated")
        return int(self._component)

    def _instance(self, call: str) -> Fmi2Instance | Fmi3Instance:
        if self._fmi is None or self._fmi.component is None:
            raise FmuError(self.name, call, self.time, "not instantiated")
        return self._fmi

    # ------------------------------------------------------------------ names
    def variable_name(self, port: str) -> str:
        """The FMU's variable for a niswarm port (identity unless mapped)."""
        return self._ports.get(port, port)

    def block(self, ports: Sequence[str]) -> PortBlock:
        names = [self.variable_name(p) for p in ports] if self._ports else ports
        return resolve_block(self.unit, ports, names, instance=self.name, time=self.time)

    # ------------------------------------------------------------------ life cycle
    def instantiate(self, *, logging: bool = False) -> None:
        if self._fmi is not None and self._fmi.component is not None:
            raise FmuError(self.name, "fmi2Instantiate", None, "already instantiated")
        md = self.unit.model_description
        fmi3 = isinstance(self.unit.library, Fmi3Library)
        memory, self._memory = self._memory, None  # the arena places one instance, once
        if memory is not None and not getattr(memory, "open", False):
            memory = None
        try:
            if fmi3:  # FMI 3 has no memory callbacks
                self._fmi = Fmi3Instance(self.unit.library, instance_name=self.name, guid=md.guid,
                                         resource_uri=self.unit.resource_uri,
                                         logging_on=logging)
            else:
                self._fmi = Fmi2Instance(self.unit.library, instance_name=self.name, guid=md.guid,
                                         resource_uri=self.unit.resource_uri,
                                         logging_on=logging, memory=memory)
        except Fmi2InstantiateError as exc:
            raise FmuError(self.name, "fmi2Instantiate", None, str(exc)) from exc
        except OSError as exc:  # the library does not load or lacks an FMI function
            raise FmuError(self.name, "load library", None, str(exc)) from exc
        self._component = self._fmi.component
        # the per-step calls, bound once (the co-simulation loop is the hottest path)
        self._set_real = self._fmi.functions["fmi2SetReal"]
        self._get_real = self._fmi.functions["fmi2GetReal"]
        self._do_step = self._fmi.functions["fmi2DoStep"]

    def setup(self, *, start_time: float, stop_time: float | None = None) -> None:
        self.time = start_time
        fmi = self._instance("fmi2SetupExperiment")
        self.check("fmi2SetupExperiment",
                   fmi.setup_experiment(start_time=start_time, stop_time=stop_time))

    def set_reals(self, values: Mapping[str, float]) -> None:
        """Set variables by niswarm port/parameter name (initialisation; not per step)."""
        if not values:
            return
        block = self.block(list(values))
        block.values[:] = [float(v) for v in values.values()]
        self.set_block(block)

    def enter_initialization(self) -> None:
        fmi = self._instance("fmi2EnterInitializationMode")
        self.check("fmi2EnterInitializationMode", fmi.enter_initialization_mode())

    def exit_initialization(self) -> None:
        fmi = self._instance("fmi2ExitInitializationMode")
        self.check("fmi2ExitInitializationMode", fmi.exit_initialization_mode())

    def terminate(self) -> None:
        self.check("fmi2Terminate", self._instance("fmi2Terminate").terminate())

    def free(self) -> None:
        """``fmi2FreeInstance``; the unit's library is unloaded with its last instance."""
        if self._fmi is not None and self._fmi.component is not None:
            self._component = None
            self._set_real = self._get_real = self._do_step = self._unavailable
            self._fmi.free()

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

    def _unavailable(self, *_args: object) -> int:
        """Stands in for the per-step calls before ``instantiate`` and after ``free``."""
        raise FmuError(self.name, "FMI call", self.time, "the instance is not instantiated "
                       "(or already freed)")
