"""niswarm's own ctypes binding of the FMI 3.0 Co-Simulation C functions the master calls.

The FMI 3.0 sibling of ``_fmi2.py`` (part of the FMU adapter, with ``_slave.py``): the same
life cycle and the same per-step calls, so :class:`~._slave.Slave` drives an FMI 3.0 FMU
exactly as an FMI 2.0 one and every call still goes through its one checkpoint
(:meth:`Slave.check`; FMI 3.0 statuses have FMI 2.0's values, OK 0 … Fatal 4).

* :class:`Fmi3Library` is one ``binaries/<arch>-<os>/<modelIdentifier><suffix>`` of an
  extracted FMI 3.0 FMU, loaded ``RTLD_LOCAL`` while an instance uses it (like
  :class:`~._fmi2.Fmi2Library`).
* :class:`Fmi3Instance` is one ``fmi3Instance`` (``fmi3InstantiateCoSimulation``, no event
  mode, no early return, no intermediate update).  Its per-step calls are FMI 2.0 shaped:
  ``functions["fmi2SetReal"]``, ``["fmi2GetReal"]`` and ``["fmi2DoStep"]`` are three C shims
  (:data:`SHIM_SOURCE`, compiled once into the build cache) that take a pointer to a small
  record (the instance and its ``fmi3SetFloat64`` / ``fmi3GetFloat64`` / ``fmi3DoStep``) as
  their component and forward to FMI 3.0 (``nValues = nValueReferences``: scalar variables;
  ``fmi3DoStep``'s out-arguments are checked, a requested termination or an early return is
  ``fmi3Discard``).  That record's address is :attr:`Fmi3Instance.component`, so the batched C
  loops of the master call FMI 3.0 FMUs through the same function-pointer signature as FMI 2.0
  ones, with one extra indirect call per FMI call.

Status names in messages stay the FMI 2.0 call names the master uses (``fmi2DoStep`` …) so
errors read the same for both versions; the FMU's own log says ``fmi3DoStep``.
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlparse

from niswarm.fmus import cache_dir, cache_key, check_model_identifier, compiler_command, compiler_identity, store_bytes

from ._fmi2 import Fmi2InstantiateError, _LibC, shared_library_suffix, status_name

__all__ = ["FUNCTIONS", "SHIM_SOURCE", "Fmi3Instance", "Fmi3InstantiateError", "Fmi3Library",
           "fmi3_binary_path", "fmi3_platform"]

_c_status = ctypes.c_int
_c_instance = ctypes.c_void_p
_c_bool = ctypes.c_bool
_c_vr_array = ctypes.POINTER(ctypes.c_uint32)
_c_real_array = ctypes.POINTER(ctypes.c_double)

LogMessageType = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int, ctypes.c_char_p,
                                  ctypes.c_char_p)

#: name -> (restype, argtypes) of every FMI 3.0 function niswarm calls.
FUNCTIONS: dict[str, tuple[object, tuple[object, ...]]] = {
    "fmi3InstantiateCoSimulation": (_c_instance, (
        ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, _c_bool, _c_bool, _c_bool, _c_bool,
        _c_vr_array, ctypes.c_size_t, ctypes.c_void_p, LogMessageType, ctypes.c_void_p)),
    "fmi3FreeInstance": (None, (_c_instance,)),
    "fmi3EnterInitializationMode": (_c_status, (_c_instance, _c_bool, ctypes.c_double,
                                                ctypes.c_double, _c_bool, ctypes.c_double)),
    "fmi3ExitInitializationMode": (_c_status, (_c_instance,)),
    "fmi3Terminate": (_c_status, (_c_instance,)),
    "fmi3SetFloat64": (_c_status, (_c_instance, _c_vr_array, ctypes.c_size_t, _c_real_array,
                                   ctypes.c_size_t)),
    "fmi3GetFloat64": (_c_status, (_c_instance, _c_vr_array, ctypes.c_size_t, _c_real_array,
                                   ctypes.c_size_t)),
    "fmi3DoStep": (_c_status, (_c_instance, ctypes.c_double, ctypes.c_double, _c_bool,
                               ctypes.POINTER(_c_bool), ctypes.POINTER(_c_bool),
                               ctypes.POINTER(_c_bool), ctypes.POINTER(ctypes.c_double))),
}

SHIM_SOURCE = r"""
/* niswarm: FMI 2.0 shaped per-step calls onto an FMI 3.0 instance (orchestrator/master/_fmi3.py). */
#include <stdbool.h>
#include <stddef.h>

typedef int (*get_fn)(void *, const unsigned int *, size_t, double *, size_t);
typedef int (*set_fn)(void *, const unsigned int *, size_t, const double *, size_t);
typedef int (*step_fn)(void *, double, double, bool, bool *, bool *, bool *, double *);

typedef struct {
    void *instance;
    set_fn set;
    get_fn get;
    step_fn step;
} niswarm_fmi3_shim;

int niswarm_fmi3_set_real(void *c, const unsigned int *vr, size_t n, const double *v) {
    const niswarm_fmi3_shim *s = (const niswarm_fmi3_shim *)c;
    return s->set(s->instance, vr, n, v, n);
}

int niswarm_fmi3_get_real(void *c, const unsigned int *vr, size_t n, double *v) {
    const niswarm_fmi3_shim *s = (const niswarm_fmi3_shim *)c;
    return s->get(s->instance, vr, n, v, n);
}

int niswarm_fmi3_do_step(void *c, double t, double h, int no_set_prior) {
    const niswarm_fmi3_shim *s = (const niswarm_fmi3_shim *)c;
    bool event = false, terminate = false, early = false;
    double last = t;
    int status = s->step(s->instance, t, h, no_set_prior != 0, &event, &terminate, &early, &last);
    if (status <= 1 && (terminate || early || event)) return 2; /* fmi3Discard */
    return status;
}
"""

_SHIM_CFLAGS = ("-shared", "-fPIC", "-O2")
_SHIM_NAME = "libniswarm_fmi3_shim.so"


class _Shim(ctypes.Structure):
    """``niswarm_fmi3_shim`` of :data:`SHIM_SOURCE`, field for field."""

    _fields_ = [("instance", ctypes.c_void_p), ("set", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("step", ctypes.c_void_p)]


def _compile_shim(cc: list[str], out: Path) -> None:
    with tempfile.TemporaryDirectory(prefix="niswarm-fmi3-") as tmp:
        src = Path(tmp, "niswarm_fmi3_shim.c")
        src.write_text(SHIM_SOURCE)
        proc = subprocess.run([*cc, *_SHIM_CFLAGS, str(src), "-o", str(Path(tmp, _SHIM_NAME))],
                              capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise OSError(f"compiling the FMI 3.0 call shim failed: {proc.stderr.strip()}")
        store_bytes(out, Path(tmp, _SHIM_NAME).read_bytes(), mode=0o755)


@functools.cache
def _shim_library() -> dict[str, ctypes._CFuncPtr]:
    """The three shims (compiled once into the build cache, mapped once per process).

    Raises:
        OSError: no C compiler, or it fails.
    """
    cc = compiler_command()
    try:
        identity = compiler_identity(cc)
    except FileNotFoundError as exc:
        raise OSError(f"FMI 3.0 FMUs need a C compiler for niswarm's call shim: {exc}") from exc
    key = cache_key([b"niswarm-fmi3-shim-1", SHIM_SOURCE.encode(), identity, "\x00".join(_SHIM_CFLAGS).encode()])
    folder = cache_dir("fmi3")
    with tempfile.TemporaryDirectory(prefix="niswarm-fmi3-") as tmp:
        path = folder / key / _SHIM_NAME if folder is not None else Path(tmp) / _SHIM_NAME
        if not path.is_file():
            _compile_shim(cc, path)
        lib = ctypes.CDLL(str(path))  # stays mapped after a temporary file is removed
    out = {"fmi2SetReal": lib.niswarm_fmi3_set_real, "fmi2GetReal": lib.niswarm_fmi3_get_real,
           "fmi2DoStep": lib.niswarm_fmi3_do_step}
    for fn in out.values():
        fn.restype = ctypes.c_int
    out["fmi2SetReal"].argtypes = out["fmi2GetReal"].argtypes = [
        ctypes.c_void_p, _c_vr_array, ctypes.c_size_t, _c_real_array]
    out["fmi2DoStep"].argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int]
    return out


def fmi3_platform() -> str:
    """The FMI 3.0 platform tuple of this process: ``x86_64-linux``, ``aarch64-darwin``, …"""
    machine = platform.machine().lower()
    arch = {"amd64": "x86_64", "x64": "x86_64", "arm64": "aarch64", "i686": "x86", "i386": "x86"}.get(machine, machine)
    system = "windows" if sys.platform.startswith("win") else "darwin" if sys.platform == "darwin" else "linux"
    return f"{arch}-{system}"


def fmi3_binary_path(unzip_dir: Path, model_identifier: str) -> Path:
    """``unzip_dir/binaries/<arch>-<os>/<model_identifier><suffix>``, checked.

    Raises:
        ValueError: the identifier is not a plain file name, or the binary is missing or
            not a regular file inside ``unzip_dir``.
    """
    check_model_identifier(model_identifier)
    root = Path(unzip_dir).resolve()
    rel = Path("binaries") / fmi3_platform() / f"{model_identifier}{shared_library_suffix()}"
    path = root / rel
    if path.is_symlink() or not path.is_file() or root not in path.resolve().parents:
        raise ValueError(f"no binary for platform {fmi3_platform()}: {rel.as_posix()} "
                         f"is missing or not a regular file")
    return path


class Fmi3Library:
    """One FMI 3.0 shared library, loaded while at least one instance uses it."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._libc = _LibC()
        self._dll: ctypes.CDLL | None = None
        self._functions: dict[str, ctypes._CFuncPtr] = {}
        self._users = 0

    @classmethod
    def for_fmu(cls, unzip_dir: Path, model_identifier: str) -> Fmi3Library:
        """The library of an extracted FMI 3.0 FMU (checked; not loaded yet)."""
        return cls(fmi3_binary_path(unzip_dir, model_identifier))

    @property
    def loaded(self) -> bool:
        return self._dll is not None

    @property
    def users(self) -> int:
        return self._users

    def acquire(self) -> dict[str, ctypes._CFuncPtr]:
        """Load the library if needed, count one more user and return its typed functions.

        Raises:
            OSError: the library cannot be loaded or lacks a function of :data:`FUNCTIONS`.
        """
        if self._dll is None:
            dll = ctypes.CDLL(str(self.path), mode=os.RTLD_LOCAL if hasattr(os, "RTLD_LOCAL") else 0)
            functions = {}
            try:
                for name, (restype, argtypes) in FUNCTIONS.items():
                    fn = getattr(dll, name)
                    fn.restype, fn.argtypes = restype, list(argtypes)
                    functions[name] = fn
            except AttributeError as exc:
                self._libc.close(dll._handle)
                raise OSError(f"{self.path.name}: missing FMI 3.0 function ({exc})") from exc
            self._dll, self._functions = dll, functions
        self._users += 1
        return self._functions

    def release(self) -> None:
        """Count one user out; unload the library when it was the last."""
        if self._users <= 0:
            raise RuntimeError(f"{self.path.name}: released more often than acquired")
        self._users -= 1
        if self._users == 0:
            dll, self._dll, self._functions = self._dll, None, {}
            if dll is not None:
                self._libc.close(dll._handle)


class Fmi3InstantiateError(Fmi2InstantiateError):
    """``fmi3InstantiateCoSimulation`` returned NULL; ``messages`` holds what the FMU logged."""


def _freed(*_args: object) -> int:
    raise RuntimeError("FMI call on a freed instance")


_PER_STEP = ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")


class Fmi3Instance:
    """One FMI 3.0 Co-Simulation instance, with :class:`~._fmi2.Fmi2Instance`'s interface.

    Args:
        library: the loaded-on-demand library (acquired here, released by :meth:`free`).
        instance_name: the instance name passed to the FMU.
        guid: the model description's instantiationToken.
        resource_uri: ``file://`` URI of the extracted ``resources`` folder (FMI 3.0 takes
            the folder's path: converted here).
        logging_on: the ``loggingOn`` argument.
        keep_messages: how many log messages to keep (the newest).

    Raises:
        Fmi3InstantiateError: ``fmi3InstantiateCoSimulation`` returned NULL.
        OSError: the library or the call shim cannot be loaded.
    """

    def __init__(self, library: Fmi3Library, *, instance_name: str, guid: str,
                 resource_uri: str, logging_on: bool = False, keep_messages: int = 50) -> None:
        self.library = library
        self.name = instance_name
        self.messages: list[str] = []
        self._keep = keep_messages
        self._logger = self._make_logger()
        shims = _shim_library()
        self._fmi3 = library.acquire()
        self._start, self._stop = 0.0, None
        resource = _uri_to_path(resource_uri)
        instance = None
        try:
            instance = self._fmi3["fmi3InstantiateCoSimulation"](
                instance_name.encode(), guid.encode(), resource.encode(), False, logging_on,
                False, False, None, 0, None, self._logger, None)
        finally:
            if not instance:
                self._fmi3 = {}
                self.functions = dict.fromkeys(_PER_STEP, _freed)
                library.release()
        if not instance:
            raise Fmi3InstantiateError(self.messages)
        self._instance: int | None = int(instance)
        self._shim = _Shim(self._instance, *(ctypes.cast(self._fmi3[n], ctypes.c_void_p).value
                                             for n in ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep")))
        self.functions = dict(shims)
        self.component: int | None = ctypes.addressof(self._shim)

    def _make_logger(self) -> ctypes._CFuncPtr:
        messages, keep = self.messages, self._keep

        def logger(_env: int | None, status: int, _category: bytes | None, message: bytes | None) -> None:
            text = message.decode("utf-8", "replace") if message else ""
            messages.append(f"[{status_name(status)}] {text}")
            del messages[:-keep]

        return LogMessageType(logger)

    def function_address(self, name: str) -> int:
        """Address of the FMI 2.0 shaped call ``name`` (for batched C loops)."""
        return ctypes.cast(self.functions[name], ctypes.c_void_p).value or 0

    def setup_experiment(self, *, start_time: float, stop_time: float | None = None) -> int:
        """Keep the start and stop times for ``fmi3EnterInitializationMode`` (FMI 3.0 has no
        fmi2SetupExperiment); always OK."""
        self._start, self._stop = start_time, stop_time
        return 0

    def enter_initialization_mode(self) -> int:
        """``fmi3EnterInitializationMode`` with the times of :meth:`setup_experiment`."""
        return self._fmi3["fmi3EnterInitializationMode"](
            self._instance, False, 0.0, self._start, self._stop is not None, self._stop or 0.0)

    def exit_initialization_mode(self) -> int:
        """``fmi3ExitInitializationMode`` (step mode: no event mode)."""
        return self._fmi3["fmi3ExitInitializationMode"](self._instance)

    def set_real(self, vr: ctypes.Array, n: int, values: ctypes.Array) -> int:
        """``fmi3SetFloat64`` of ``n`` scalar variables."""
        return self._fmi3["fmi3SetFloat64"](self._instance, vr, n, values, n)

    def get_real(self, vr: ctypes.Array, n: int, values: ctypes.Array) -> int:
        """``fmi3GetFloat64`` of ``n`` scalar variables into ``values``."""
        return self._fmi3["fmi3GetFloat64"](self._instance, vr, n, values, n)

    def do_step(self, time: float, step: float) -> int:
        """``fmi3DoStep(time, step, noSetFMUStatePriorToCurrentPoint=true)`` through the shim."""
        return self.functions["fmi2DoStep"](self.component, time, step, 1)

    def terminate(self) -> int:
        """``fmi3Terminate``."""
        return self._fmi3["fmi3Terminate"](self._instance)

    def free(self) -> None:
        """``fmi3FreeInstance``, then release the library (idempotent)."""
        if self._instance is None:
            return
        instance, self._instance, self.component = self._instance, None, None
        try:
            self._fmi3["fmi3FreeInstance"](instance)
        finally:
            self._fmi3 = {}
            self.functions = dict.fromkeys(_PER_STEP, _freed)
            self.library.release()


def _uri_to_path(uri: str) -> str:
    """A ``file://`` URI as the folder path FMI 3.0's resourcePath wants (trailing separator)."""
    parsed = urlparse(uri)
    path = unquote(parsed.path) if parsed.scheme == "file" else uri
    return path if path.endswith(("/", os.sep)) else path + os.sep

