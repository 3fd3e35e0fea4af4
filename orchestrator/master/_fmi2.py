"""niswarm's own ctypes binding of the FMI 2.0 Co-Simulation C functions it calls.

Part of the FMU adapter (with ``_slave.py`` and ``_batch.py``).  Nothing here depends on
fmpy: fmpy reads model descriptions and validates, this module loads the binary and calls
it.  It is self-contained (it imports only :func:`niswarm.fmus.check_model_identifier`, keeps
no global mutable state) so that an out-of-process FMU worker can use it as it is.

* :class:`Fmi2Library` is one shared library ``binaries/<platform>/<modelIdentifier><suffix>``
  of an extracted FMU, loaded with :class:`ctypes.CDLL` (``RTLD_LOCAL``: two FMUs never
  interpose each other's symbols), with ``argtypes``/``restype`` declared for every function
  in :data:`FUNCTIONS`.  Instances share it and count themselves in and out; the library is
  unloaded (``dlclose``) when the last instance is freed, so a process that runs thousands
  of scenarios does not accumulate mappings.  That is safe because every component of the
  library has been freed by ``fmi2FreeInstance`` first and no function pointer of it is used
  afterwards (:class:`Fmi2Instance` drops its own); an FMU that leaves threads running past
  ``fmi2FreeInstance`` breaks the FMI contract and is not supported in-process.
* :class:`Fmi2Instance` is one ``fmi2Component``: its callbacks (a logger that keeps the last
  messages; ``allocateMemory``/``freeMemory`` are libc's ``calloc``/``free`` themselves, or
  an instance arena's C functions (``memory``, :class:`~._arena.InstanceArena`, for
  niswarm's own FMUs: its window is open around ``fmi2Instantiate`` only), so no Python runs
  when the FMU allocates) and thin methods that return the raw ``fmi2Status``.
  Deciding what a status means is the caller's job (:meth:`Slave.check`).

Only FMI 2.0 is bound; the functions are those niswarm's master calls.
"""

from __future__ import annotations

import contextlib
import ctypes
import enum
import os
import struct
import sys
from collections.abc import Sequence
from pathlib import Path

from niswarm.fmus import check_model_identifier

__all__ = ["FUNCTIONS", "CallbackFunctions", "Fmi2Instance", "Fmi2InstantiateError",
           "Fmi2Library", "Fmi2Status", "binary_path", "fmi2_platform",
           "shared_library_suffix", "status_name"]

_c_status = ctypes.c_int
_c_component = ctypes.c_void_p
_c_bool = ctypes.c_int
_c_vr_array = ctypes.POINTER(ctypes.c_uint32)
_c_real_array = ctypes.POINTER(ctypes.c_double)

# void logger(env, instanceName, status, category, message, ...): ctypes cannot receive the
# variadic arguments, so ``message`` arrives unformatted (niswarm's own FMUs pre-format it).
LoggerType = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int,
                              ctypes.c_char_p, ctypes.c_char_p)
AllocateType = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)
FreeType = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
StepFinishedType = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class CallbackFunctions(ctypes.Structure):
    """``fmi2CallbackFunctions`` (fmi2FunctionTypes.h), field for field."""

    _fields_ = [("logger", LoggerType), ("allocateMemory", AllocateType),
                ("freeMemory", FreeType), ("stepFinished", StepFinishedType),
                ("componentEnvironment", ctypes.c_void_p)]


#: name -> (restype, argtypes) of every FMI 2.0 function niswarm calls.
FUNCTIONS: dict[str, tuple[object, tuple[object, ...]]] = {
    "fmi2Instantiate": (_c_component, (ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                                       ctypes.c_char_p, ctypes.POINTER(CallbackFunctions),
                                       _c_bool, _c_bool)),
    "fmi2FreeInstance": (None, (_c_component,)),
    "fmi2SetupExperiment": (_c_status, (_c_component, _c_bool, ctypes.c_double,
                                        ctypes.c_double, _c_bool, ctypes.c_double)),
    "fmi2EnterInitializationMode": (_c_status, (_c_component,)),
    "fmi2ExitInitializationMode": (_c_status, (_c_component,)),
    "fmi2Terminate": (_c_status, (_c_component,)),
    "fmi2SetReal": (_c_status, (_c_component, _c_vr_array, ctypes.c_size_t, _c_real_array)),
    "fmi2GetReal": (_c_status, (_c_component, _c_vr_array, ctypes.c_size_t, _c_real_array)),
    "fmi2DoStep": (_c_status, (_c_component, ctypes.c_double, ctypes.c_double, _c_bool)),
}

_CO_SIMULATION = 1  # fmi2Type fmi2CoSimulation


class Fmi2Status(enum.IntEnum):
    """``fmi2Status`` values."""

    OK = 0
    WARNING = 1
    DISCARD = 2
    ERROR = 3
    FATAL = 4
    PENDING = 5


def status_name(status: int) -> str:
    """``'OK'``, ``'Error'``, … for a status value (the number itself when unknown)."""
    try:
        return Fmi2Status(status).name.capitalize()
    except ValueError:
        return str(status)


def fmi2_platform() -> str:
    """The FMI 2.0 platform folder of this process: ``linux64``, ``win64``, ``darwin64``, …"""
    bits = struct.calcsize("P") * 8
    if sys.platform.startswith("win"):
        return f"win{bits}"
    if sys.platform == "darwin":
        return f"darwin{bits}"
    return f"linux{bits}"


def shared_library_suffix() -> str:
    """``.so``, ``.dll`` or ``.dylib``."""
    if sys.platform.startswith("win"):
        return ".dll"
    return ".dylib" if sys.platform == "darwin" else ".so"


def binary_path(unzip_dir: Path, model_identifier: str) -> Path:
    """``unzip_dir/binaries/<platform>/<model_identifier><suffix>``, checked.

    Raises:
        ValueError: the identifier is not a plain file name, or the binary is missing or
            not a regular file inside ``unzip_dir``.
    """
    check_model_identifier(model_identifier)
    root = Path(unzip_dir).resolve()
    rel = Path("binaries") / fmi2_platform() / f"{model_identifier}{shared_library_suffix()}"
    path = root / rel
    if path.is_symlink() or not path.is_file() or root not in path.resolve().parents:
        raise ValueError(f"no binary for platform {fmi2_platform()}: {rel.as_posix()} "
                         f"is missing or not a regular file")
    return path


class _LibC:
    """libc's ``calloc``, ``free`` and ``dlclose`` (loaded per use, never stored globally)."""

    def __init__(self) -> None:
        if sys.platform.startswith("win"):
            crt = ctypes.cdll.msvcrt
            self.calloc, self.free = crt.calloc, crt.free
            self.close = ctypes.windll.kernel32.FreeLibrary
        else:
            process = ctypes.CDLL(None)  # the symbols already loaded: libc and libdl
            self.calloc, self.free, self.close = process.calloc, process.free, process.dlclose
        self.calloc.restype, self.calloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t] * 2
        self.free.restype, self.free.argtypes = None, [ctypes.c_void_p]
        self.close.restype, self.close.argtypes = ctypes.c_int, [ctypes.c_void_p]


class Fmi2Library:
    """One FMI 2.0 shared library, loaded while at least one instance uses it.

    Args:
        path: the shared library file (see :func:`binary_path`).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._libc = _LibC()
        self._dll: ctypes.CDLL | None = None
        self._functions: dict[str, ctypes._CFuncPtr] = {}
        self._users = 0

    @classmethod
    def for_fmu(cls, unzip_dir: Path, model_identifier: str) -> Fmi2Library:
        """The library of an extracted FMU (checked by :func:`binary_path`; not loaded yet)."""
        return cls(binary_path(unzip_dir, model_identifier))

    @property
    def loaded(self) -> bool:
        """Whether the library is mapped into the process now."""
        return self._dll is not None

    @property
    def users(self) -> int:
        """How many instances hold the library."""
        return self._users

    def acquire(self) -> dict[str, ctypes._CFuncPtr]:
        """Load the library if needed, count one more user and return its typed functions.

        Raises:
            OSError: the library cannot be loaded or lacks a function of :data:`FUNCTIONS`.
        """
        if self._dll is None:
            self._load()
        self._users += 1
        return self._functions

    def release(self) -> None:
        """Count one user out; unload the library when it was the last."""
        if self._users <= 0:
            raise RuntimeError(f"{self.path.name}: released more often than acquired")
        self._users -= 1
        if self._users == 0:
            self._unload()

    def _load(self) -> None:
        dll = ctypes.CDLL(str(self.path), mode=os.RTLD_LOCAL if hasattr(os, "RTLD_LOCAL") else 0)
        functions = {}
        try:
            for name, (restype, argtypes) in FUNCTIONS.items():
                fn = getattr(dll, name)
                fn.restype, fn.argtypes = restype, list(argtypes)
                functions[name] = fn
        except AttributeError as exc:
            self._libc.close(dll._handle)
            raise OSError(f"{self.path.name}: missing FMI function ({exc})") from exc
        self._dll, self._functions = dll, functions

    def _unload(self) -> None:
        dll, self._dll, self._functions = self._dll, None, {}
        if dll is not None:
            self._libc.close(dll._handle)


class Fmi2InstantiateError(RuntimeError):
    """``fmi2Instantiate`` returned NULL; ``messages`` holds what the FMU logged."""

    def __init__(self, messages: Sequence[str]) -> None:
        self.messages = tuple(messages)
        super().__init__(" | ".join(self.messages[-5:]) or "no message from the FMU")


def _freed(*_args: object) -> int:
    raise RuntimeError("FMI call on a freed instance")


class Fmi2Instance:
    """One Co-Simulation instance (``fmi2Component``) of a :class:`Fmi2Library`.

    Construction calls ``fmi2Instantiate``; :meth:`free` calls ``fmi2FreeInstance`` and
    releases the library.  Every other method returns the raw ``fmi2Status``.

    Args:
        library: the loaded-on-demand library (acquired here, released by :meth:`free`).
        instance_name: the instance name passed to the FMU.
        guid: the model description's GUID.
        resource_uri: ``file://`` URI of the extracted ``resources`` folder.
        logging_on: the ``loggingOn`` argument (debug messages from the FMU).
        keep_messages: how many log messages to keep (the newest).
        memory: an instance arena (``allocate_address``, ``free_address``, ``window()``)
            whose callbacks the FMU gets instead of libc's; None: calloc and free.

    Raises:
        Fmi2InstantiateError: ``fmi2Instantiate`` returned NULL.
        OSError: the library cannot be loaded.
    """

    def __init__(self, library: Fmi2Library, *, instance_name: str, guid: str,
                 resource_uri: str, logging_on: bool = False, keep_messages: int = 50,
                 memory: object | None = None) -> None:
        self.library = library
        self.name = instance_name
        self.messages: list[str] = []
        self._keep = keep_messages
        self._callbacks = self._make_callbacks(library._libc, memory)
        self.functions = library.acquire()
        component = None
        window = memory.window() if memory is not None else contextlib.nullcontext()
        try:
            with window:
                component = self.functions["fmi2Instantiate"](
                    instance_name.encode(), _CO_SIMULATION, guid.encode(), resource_uri.encode(),
                    ctypes.byref(self._callbacks), 0, 1 if logging_on else 0)
        finally:
            if not component:  # NULL, or an exception: this instance holds nothing
                self.functions = dict.fromkeys(FUNCTIONS, _freed)
                library.release()
        if not component:
            raise Fmi2InstantiateError(self.messages)
        self.component: int | None = int(component)

    def _make_callbacks(self, libc: _LibC, memory: object | None) -> CallbackFunctions:
        messages, keep = self.messages, self._keep

        def logger(_env: int | None, _name: bytes | None, status: int, _category: bytes | None,
                   message: bytes | None) -> None:
            text = message.decode("utf-8", "replace") if message else ""
            messages.append(f"[{status_name(status)}] {text}")
            del messages[:-keep]

        callbacks = CallbackFunctions()
        callbacks.logger = LoggerType(logger)
        if memory is not None:
            callbacks.allocateMemory = AllocateType(memory.allocate_address)
            callbacks.freeMemory = FreeType(memory.free_address)
        else:
            callbacks.allocateMemory = ctypes.cast(libc.calloc, AllocateType)
            callbacks.freeMemory = ctypes.cast(libc.free, FreeType)
        callbacks.stepFinished = StepFinishedType()  # NULL: steps are synchronous
        callbacks.componentEnvironment = None
        return callbacks

    def function_address(self, name: str) -> int:
        """Address of the library's FMI function ``name`` (for batched C loops)."""
        return ctypes.cast(self.functions[name], ctypes.c_void_p).value or 0

    def setup_experiment(self, *, start_time: float, stop_time: float | None = None) -> int:
        """``fmi2SetupExperiment`` without a tolerance; ``stop_time`` None: undefined [s]."""
        return self.functions["fmi2SetupExperiment"](
            self.component, 0, 0.0, start_time, 1 if stop_time is not None else 0,
            stop_time or 0.0)

    def enter_initialization_mode(self) -> int:
        """``fmi2EnterInitializationMode``."""
        return self.functions["fmi2EnterInitializationMode"](self.component)

    def exit_initialization_mode(self) -> int:
        """``fmi2ExitInitializationMode``."""
        return self.functions["fmi2ExitInitializationMode"](self.component)

    def set_real(self, vr: ctypes.Array, n: int, values: ctypes.Array) -> int:
        """``fmi2SetReal`` of ``n`` value references (``c_uint32`` and ``c_double`` arrays)."""
        return self.functions["fmi2SetReal"](self.component, vr, n, values)

    def get_real(self, vr: ctypes.Array, n: int, values: ctypes.Array) -> int:
        """``fmi2GetReal`` of ``n`` value references into ``values``."""
        return self.functions["fmi2GetReal"](self.component, vr, n, values)

    def do_step(self, time: float, step: float) -> int:
        """``fmi2DoStep(time, step, noSetFMUStatePriorToCurrentPoint=true)`` [s]."""
        return self.functions["fmi2DoStep"](self.component, time, step, 1)

    def terminate(self) -> int:
        """``fmi2Terminate``."""
        return self.functions["fmi2Terminate"](self.component)

    def free(self) -> None:
        """``fmi2FreeInstance``, then release the library (idempotent)."""
        if self.component is None:
            return
        component, self.component = self.component, None
        try:
            self.functions["fmi2FreeInstance"](component)
        finally:
            self.functions = dict.fromkeys(FUNCTIONS, _freed)
            self.library.release()
