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
  their component and forward to FMI 3.0 (``nValues = nValueReferences`` for scalar
  variables; an element of a ``Float64`` array, ``position[1]``, has a virtual value
  reference the shim resolves: :class:`ArrayElements`; a get or set is still one FMI call,
  of the scalars asked for and each array touched, whole; ``fmi3DoStep``'s out-arguments are
  checked, a requested termination or an early return is
  ``fmi3Discard``).  That record's address is :attr:`Fmi3Instance.component`, so the batched C
  loops of the master call FMI 3.0 FMUs through the same function-pointer signature as FMI 2.0
  ones, with one extra indirect call per FMI call.

Status names in messages stay the FMI 2.0 call names the master uses (``fmi2DoStep`` …) so
errors read the same for both versions; the FMU's own log says ``fmi3DoStep``.
"""

from __future__ import annotations

import ctypes
import functools
import itertools
import math
import os
import platform
import subprocess
import sys
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

from niswarm.fmus import cache_dir, cache_key, check_model_identifier, compiler_command, compiler_identity, store_bytes

from ._fmi2 import Fmi2InstantiateError, _LibC, shared_library_suffix, status_name

__all__ = ["FUNCTIONS", "MAX_ARRAY_ELEMENTS", "SHIM_SOURCE", "ArrayElements", "Fmi3Instance",
           "Fmi3InstantiateError", "Fmi3Library", "array_shape", "fmi3_binary_path", "fmi3_platform"]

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

/* One element of an array variable, addressed by a virtual value reference base + k:
   the array's own value reference, its size, the element's offset in it, and where the
   array's copy starts in the shadow buffer (what the master last set, from the starts). */
typedef struct {
    unsigned int vr, size, offset, shadow;
} niswarm_fmi3_element;

typedef struct {
    void *instance;
    set_fn set;
    get_fn get;
    step_fn step;
    unsigned int base;
    size_t n_elements;
    const niswarm_fmi3_element *elements;
    double *shadow;
    double *scratch;
    size_t capacity;      /* the longest request made as one call (longer: value by value) */
    unsigned int *refs;   /* (capacity): the one call's value references */
    size_t *at;           /* (capacity): where each of them starts in values */
    double *values;       /* (capacity + the shadow's size): the one call's values */
} niswarm_fmi3_shim;

static const niswarm_fmi3_element *element(const niswarm_fmi3_shim *s, unsigned int vr) {
    if (vr < s->base || (size_t)(vr - s->base) >= s->n_elements) return NULL;
    return &s->elements[vr - s->base];
}

/* The request vr[0..n) as one fmi3 call: its scalar variables in request order, then each
   array one of its elements belongs to, once, whole.  Returns the number of references
   (refs[j] starting at values[at[j]]); *first_array: the index of the first array.  For a
   set (v not NULL) values gets the scalars' values and the arrays' shadow copies. */
static size_t gather(const niswarm_fmi3_shim *s, const unsigned int *vr, size_t n, const double *v,
                     size_t *first_array, size_t *n_values) {
    size_t nr = 0, nv = 0;
    for (size_t i = 0; i < n; ++i) {
        if (element(s, vr[i]) != NULL) continue;
        if (v != NULL) s->values[nv] = v[i];
        s->at[nr] = nv++;
        s->refs[nr++] = vr[i];
    }
    *first_array = nr;
    for (size_t i = 0; i < n; ++i) {
        const niswarm_fmi3_element *e = element(s, vr[i]);
        size_t j = *first_array;
        if (e == NULL) continue;
        while (j < nr && s->refs[j] != e->vr) ++j;
        if (j < nr) continue;
        if (v != NULL)
            for (unsigned int q = 0; q < e->size; ++q) s->values[nv + q] = s->shadow[e->shadow + q];
        s->at[nr] = nv;
        s->refs[nr++] = e->vr;
        nv += e->size;
    }
    *n_values = nv;
    return nr;
}

/* The array of element e in the one call's values. */
static size_t array_at(const niswarm_fmi3_shim *s, size_t first_array, size_t nr, const niswarm_fmi3_element *e) {
    size_t j = first_array;
    while (j < nr && s->refs[j] != e->vr) ++j;
    return s->at[j];
}

/* Value by value (a request longer than the capacity): one call per scalar, one per element. */
static int set_each(const niswarm_fmi3_shim *s, const unsigned int *vr, size_t n, const double *v) {
    int worst = 0;
    for (size_t i = 0; i < n && worst <= 1; ++i) {
        const niswarm_fmi3_element *e = element(s, vr[i]);
        int status;
        if (e == NULL) {
            status = s->set(s->instance, &vr[i], 1, &v[i], 1);
        } else {
            s->shadow[e->shadow + e->offset] = v[i];
            status = s->set(s->instance, &e->vr, 1, &s->shadow[e->shadow], e->size);
        }
        if (status > worst) worst = status;
    }
    return worst;
}

static int get_each(const niswarm_fmi3_shim *s, const unsigned int *vr, size_t n, double *v) {
    int worst = 0;
    for (size_t i = 0; i < n && worst <= 1; ++i) {
        const niswarm_fmi3_element *e = element(s, vr[i]);
        int status;
        if (e == NULL) {
            status = s->get(s->instance, &vr[i], 1, &v[i], 1);
        } else {
            status = s->get(s->instance, &e->vr, 1, s->scratch, e->size);
            v[i] = s->scratch[e->offset];
        }
        if (status > worst) worst = status;
    }
    return worst;
}

/* A set: each element written into its array's shadow copy (in request order), then one
   fmi3SetFloat64 of the scalars and the whole arrays touched. */
int niswarm_fmi3_set_real(void *c, const unsigned int *vr, size_t n, const double *v) {
    const niswarm_fmi3_shim *s = (const niswarm_fmi3_shim *)c;
    size_t first_array, nv, nr;
    if (s->n_elements == 0) return s->set(s->instance, vr, n, v, n);
    if (n > s->capacity) return set_each(s, vr, n, v);
    for (size_t i = 0; i < n; ++i) {
        const niswarm_fmi3_element *e = element(s, vr[i]);
        if (e != NULL) s->shadow[e->shadow + e->offset] = v[i];
    }
    nr = gather(s, vr, n, v, &first_array, &nv);
    return s->set(s->instance, s->refs, nr, s->values, nv);
}

/* A get: one fmi3GetFloat64 of the scalars and the whole arrays asked for, then each value
   picked from it. */
int niswarm_fmi3_get_real(void *c, const unsigned int *vr, size_t n, double *v) {
    const niswarm_fmi3_shim *s = (const niswarm_fmi3_shim *)c;
    size_t first_array, nv, nr, k = 0;
    int status;
    if (s->n_elements == 0) return s->get(s->instance, vr, n, v, n);
    if (n > s->capacity) return get_each(s, vr, n, v);
    nr = gather(s, vr, n, NULL, &first_array, &nv);
    status = s->get(s->instance, s->refs, nr, s->values, nv);
    if (status > 1) return status;
    for (size_t i = 0; i < n; ++i) {
        const niswarm_fmi3_element *e = element(s, vr[i]);
        v[i] = e == NULL ? s->values[k++] : s->values[array_at(s, first_array, nr, e) + e->offset];
    }
    return status;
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


class _Element(ctypes.Structure):
    """``niswarm_fmi3_element`` of :data:`SHIM_SOURCE`, field for field."""

    _fields_ = [("vr", ctypes.c_uint), ("size", ctypes.c_uint), ("offset", ctypes.c_uint),
                ("shadow", ctypes.c_uint)]


class _Shim(ctypes.Structure):
    """``niswarm_fmi3_shim`` of :data:`SHIM_SOURCE`, field for field."""

    _fields_ = [("instance", ctypes.c_void_p), ("set", ctypes.c_void_p),
                ("get", ctypes.c_void_p), ("step", ctypes.c_void_p), ("base", ctypes.c_uint),
                ("n_elements", ctypes.c_size_t), ("elements", ctypes.c_void_p),
                ("shadow", ctypes.c_void_p), ("scratch", ctypes.c_void_p), ("capacity", ctypes.c_size_t),
                ("refs", ctypes.c_void_p), ("at", ctypes.c_void_p), ("values", ctypes.c_void_p)]


#: arrays larger than this are not addressable element by element
MAX_ARRAY_ELEMENTS = 4096
_SCALARS_AT_ONCE = 1024  # with the elements: the longest get or set the shim makes one FMI call


@dataclass(frozen=True, slots=True)
class ArrayElements:
    """The elements of an FMI 3.0 FMU's ``Float64`` array variables as scalar variables.

    ``names`` maps ``position[1]`` (0-based, one ``[i]`` per dimension, row-major) to a
    virtual value reference ``base + k``; ``table[k]`` is (the array's value reference, its
    size, the element's offset, the array's offset in the shadow buffer); ``starts`` is the
    shadow buffer's initial content (every array's start values), ``causality`` the
    elements' causalities.  The call shims resolve virtual references: a get reads the
    whole array and picks the element, a set writes the element into the shadow copy and
    sets the whole array (FMI 3.0 allows no get before initialisation).
    """

    base: int
    table: tuple[tuple[int, int, int, int], ...]
    names: Mapping[str, int]
    causality: Mapping[str, str]
    starts: tuple[float, ...]

    @classmethod
    def of(cls, variables: Sequence[Any]) -> ArrayElements:
        """The addressable elements of ``variables`` (fmpy model variables)."""
        base = max((int(v.valueReference) for v in variables), default=-1) + 1
        table: list[tuple[int, int, int, int]] = []
        names: dict[str, int] = {}
        causality: dict[str, str] = {}
        starts: list[float] = []
        for v in variables:
            shape = array_shape(v)
            size = math.prod(shape) if shape else 0
            if v.type != "Float64" or not shape or not 0 < size <= MAX_ARRAY_ELEMENTS:
                continue
            values = _starts(v.start, size)
            for offset, index in enumerate(itertools.product(*(range(d) for d in shape))):
                name = v.name + "".join(f"[{i}]" for i in index)
                names[name] = base + len(table)
                causality[name] = v.causality
                table.append((int(v.valueReference), size, offset, len(starts)))
            starts += values
        if base + len(table) > 0xFFFFFFFF:
            return cls(base, (), {}, {}, ())
        return cls(base, tuple(table), names, causality, tuple(starts))


def array_shape(variable: Any) -> tuple[int, ...]:
    """The dimensions of an FMI 3.0 model variable (() for a scalar; a structural
    parameter's start for a dimension it sizes)."""
    dims = getattr(variable, "dimensions", None) or []
    shape = []
    for d in dims:
        text = d.start if d.start is not None else getattr(d.variable, "start", None)
        try:
            shape.append(int(text))
        except (TypeError, ValueError):
            return ()
    return tuple(shape)


def _starts(text: object, size: int) -> list[float]:
    parts = str(text).split() if text is not None else []
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) == 1:
        values *= size
    return values if len(values) == size else [0.0] * size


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
    key = cache_key([b"niswarm-fmi3-shim-3", SHIM_SOURCE.encode(), identity, "\x00".join(_SHIM_CFLAGS).encode()])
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

    def __init__(self, path: Path, elements: ArrayElements | None = None) -> None:
        self.path = Path(path)
        self.elements = elements  # array elements addressable as scalars (None: none)
        self._libc = _LibC()
        self._dll: ctypes.CDLL | None = None
        self._functions: dict[str, ctypes._CFuncPtr] = {}
        self._users = 0

    @classmethod
    def for_fmu(cls, unzip_dir: Path, model_identifier: str,
                elements: ArrayElements | None = None) -> Fmi3Library:
        """The library of an extracted FMI 3.0 FMU (checked; not loaded yet)."""
        return cls(fmi3_binary_path(unzip_dir, model_identifier), elements)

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
        self._elements(library.elements)
        self.functions = dict(shims)
        self.component: int | None = ctypes.addressof(self._shim)

    def _elements(self, elements: ArrayElements | None) -> None:
        """Give the shim the array-element table, a shadow copy of the arrays and scratch
        (kept alive by this instance)."""
        if elements is None or not elements.table:
            return
        self._table = (_Element * len(elements.table))(*(_Element(*row) for row in elements.table))
        self._shadow = (ctypes.c_double * len(elements.starts))(*elements.starts)
        self._scratch = (ctypes.c_double * max(row[1] for row in elements.table))()
        # a request of up to this many values is one call (longer: value by value)
        capacity = len(elements.table) + _SCALARS_AT_ONCE
        self._refs = (ctypes.c_uint * capacity)()
        self._at = (ctypes.c_size_t * capacity)()
        self._values = (ctypes.c_double * (capacity + len(elements.starts)))()
        self._shim.base, self._shim.n_elements = elements.base, len(elements.table)
        self._shim.elements = ctypes.addressof(self._table)
        self._shim.shadow = ctypes.addressof(self._shadow)
        self._shim.scratch = ctypes.addressof(self._scratch)
        self._shim.capacity = capacity
        self._shim.refs, self._shim.at = ctypes.addressof(self._refs), ctypes.addressof(self._at)
        self._shim.values = ctypes.addressof(self._values)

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
        """``fmi3SetFloat64`` of ``n`` scalar variables or array elements (the shim)."""
        return self.functions["fmi2SetReal"](self.component, vr, n, values)

    def get_real(self, vr: ctypes.Array, n: int, values: ctypes.Array) -> int:
        """``fmi3GetFloat64`` of ``n`` scalar variables or array elements into ``values``."""
        return self.functions["fmi2GetReal"](self.component, vr, n, values)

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

