"""Batched FMI calls: one phase of a communication point on many slaves at once.

Part of the FMU adapter (with ``_slave.py`` and ``_fmi2.py``): at every communication point the master
makes the same call on every instance.  :class:`RealBatch` (``fmi2SetReal`` /
``fmi2GetReal`` of one port block on n slaves) and :class:`StepBatch` (``fmi2DoStep``)
do that through a small C loop (``c/niswarm_batch.c``, compiled once per install into the
build cache and loaded once per process), one ctypes call per phase instead of one per
instance.  When no C
compiler is available, the same classes loop in Python over the same function pointers.
Either way every status passes :meth:`Slave.check` (the one checkpoint).
"""

from __future__ import annotations

import ctypes
import enum
import functools
import math
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from niswarm.fmus import (
    cache_dir,
    cache_key,
    compiler_command,
    compiler_identity,
    store_bytes,
)

from ._arena import InstanceArena
from ._slave import PortBlock
from ._slave_protocol import SlaveProtocol
from ._stage import NativeKernel, Signal

__all__ = [
    "BatchLibrary",
    "LoopFailure",
    "LoopPhase",
    "NativeLoop",
    "PlantPorts",
    "port_addresses",
    "RealBatch",
    "RealCall",
    "StepBatch",
    "callable_from_c",
]

_WARNING = 1


class RealCall(enum.Enum):
    SET = "fmi2SetReal"
    GET = "fmi2GetReal"


_SOURCES = "c"  # every .c file of it: the loop and each stage's kernel (stage_*.c)
_CFLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-pthread")
_LIB_NAME = "libniswarm_batch.so"


def _sources(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.suffix in (".c", ".h"))


def _compile_library(cc: list[str], folder: Path, out: Path) -> bool:
    sources = [str(p) for p in _sources(folder) if p.suffix == ".c"]
    proc = subprocess.run([*cc, *_CFLAGS, f"-I{folder}", *sources, "-o", str(out), "-lm"],
                          capture_output=True, text=True, check=False)
    return proc.returncode == 0


@functools.cache
def _library(key: str, cc: tuple[str, ...], folder: Path | None) -> ctypes.CDLL | None:
    """The loaded batch library for cache ``key``: compiled at most once per process
    (and once per install when the build cache ``folder`` is enabled); None when the
    compiler fails.  Memoised: a process never maps the library twice."""
    source = resources.files("niswarm.orchestrator.master").joinpath(_SOURCES)
    with resources.as_file(source) as src:
        if folder is not None:
            lib_path = folder / key / _LIB_NAME
            if not lib_path.is_file():
                with tempfile.TemporaryDirectory(prefix="niswarm-batch-") as tmp:
                    if not _compile_library(list(cc), src, Path(tmp) / _LIB_NAME):
                        return None
                    store_bytes(lib_path, (Path(tmp) / _LIB_NAME).read_bytes(), mode=0o755)
            return ctypes.CDLL(str(lib_path))
        with tempfile.TemporaryDirectory(prefix="niswarm-batch-") as tmp:
            lib_path = Path(tmp) / _LIB_NAME
            if not _compile_library(list(cc), src, lib_path):
                return None
            return ctypes.CDLL(str(lib_path))  # stays mapped after the file is removed


def _declare(lib: ctypes.CDLL) -> tuple[ctypes._CFuncPtr, ...]:
    real, step, loop = lib.niswarm_batch_real, lib.niswarm_batch_step, lib.niswarm_loop_run
    start, stop = lib.niswarm_pool_start, lib.niswarm_pool_stop
    start.restype, start.argtypes = ctypes.c_int, [ctypes.c_void_p, ctypes.c_int]
    stop.restype, stop.argtypes = None, [ctypes.c_void_p]
    real.restype = step.restype = ctypes.c_int
    real.argtypes = [ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                     ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p]
    step.argtypes = [ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                     ctypes.c_double, ctypes.c_void_p]
    loop.restype = ctypes.c_long
    loop.argtypes = [ctypes.c_void_p, ctypes.c_long, ctypes.c_long, ctypes.c_void_p,
                     ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    return real, step, loop, start, stop


class BatchLibrary:
    """The compiled batch loops, or ``None`` members when no compiler is available."""

    def __init__(self, real: ctypes._CFuncPtr | None, step: ctypes._CFuncPtr | None,
                 loop: ctypes._CFuncPtr | None = None, pool_start: ctypes._CFuncPtr | None = None,
                 pool_stop: ctypes._CFuncPtr | None = None, *,
                 library: ctypes.CDLL | None = None) -> None:
        self.real, self.step, self.loop = real, step, loop
        self.pool_start, self.pool_stop = pool_start, pool_stop
        self._library = library

    def kernel(self, name: str) -> int | None:
        """The address of the stage kernel ``name`` (a function of ``c/stage_*.c``), or None
        without a compiled library or when it has no such function."""
        if self._library is None:
            return None
        try:
            return ctypes.cast(getattr(self._library, name), ctypes.c_void_p).value
        except AttributeError:
            return None

    @property
    def compiled(self) -> bool:
        return self.real is not None

    def instance_arena(self, *, huge: bool | None = None) -> InstanceArena | None:
        """A new arena for FMU instances (``c/niswarm_arena.c``), or None without a
        compiled library; ``huge``: ask for huge pages (None: where the kernel offers them)."""
        if huge is None or self._library is None:
            return InstanceArena.create(self._library)
        return InstanceArena(self._library, huge=huge)

    @classmethod
    def from_library(cls, lib: ctypes.CDLL) -> BatchLibrary:
        """The batch loops of an already loaded build of ``c/`` (benchmarks comparing builds)."""
        return cls(*_declare(lib), library=lib)

    @classmethod
    def load(cls) -> BatchLibrary:
        """The batch loops of ``c/niswarm_batch.c``: compiled once per install into the
        build cache (``niswarm.fmus.cache_dir("batch")``, keyed by the source, the compiler
        and its flags) and loaded once per process; Python loops when no compiler works."""
        cc = compiler_command()
        try:
            identity = compiler_identity(cc)
        except FileNotFoundError:
            return cls(None, None)
        folder = resources.files("niswarm.orchestrator.master").joinpath(_SOURCES)
        with resources.as_file(folder) as src:
            parts = [p.name.encode() + b"\x00" + p.read_bytes() for p in _sources(Path(src))]
        key = cache_key([b"niswarm-batch-2", *parts, identity, "\x00".join(_CFLAGS).encode()])
        lib = _library(key, tuple(cc), cache_dir("batch"))
        return cls(*_declare(lib), library=lib) if lib is not None else cls(None, None)


def _pointers(items: Sequence[int]) -> ctypes.Array:
    return (ctypes.c_void_p * len(items))(*items)


class RealBatch:
    """One port block (same ports) on each of ``slaves``; ``values`` is (n, k), C order."""

    def __init__(self, lib: BatchLibrary, call: RealCall, slaves: Sequence[SlaveProtocol],
                 blocks: Sequence[PortBlock]) -> None:
        self.lib, self.call_kind, self.slaves = lib, call, tuple(slaves)
        self.n, self.k = len(self.slaves), (blocks[0].size if blocks else 0)
        self.values = np.zeros((self.n, self.k))  # never reallocated: its address is cached
        self._values_ptr = self.values.ctypes.data
        self._blocks = tuple(blocks)
        if lib.compiled:  # addresses exist for in-process slaves only
            self._fns = _pointers([s.function_address(call.value) for s in self.slaves])
            self._comps = _pointers([s.component_address for s in self.slaves])
            self._vrs = _pointers([ctypes.addressof(b._vr) for b in blocks])
        self._status = (ctypes.c_int * max(self.n, 1))()

    def __call__(self, time: float | None = None) -> None:
        """One call on every slave; ``time`` [s] (the communication point) names the time
        in the error of a failing slave."""
        if self.lib.real is not None:
            failed = self.lib.real(self.n, self._fns, self._comps, self._vrs, self.k,
                                   self._values_ptr, self._status)
            if failed >= 0:
                slave = self.slaves[failed]
                slave.time = time if time is not None else slave.time
                slave.check(self.call_kind.value, self._status[failed])
            return
        for i, (slave, block) in enumerate(zip(self.slaves, self._blocks)):
            if self.call_kind is RealCall.SET:
                block.values[:] = self.values[i]
                slave.set_block(block)
            else:
                slave.get_block(block)
                self.values[i] = block.values


@dataclass(frozen=True, slots=True, eq=False)
class PlantPorts:
    """One port block on many slaves, as a C kernel calls it (``_stage.PortAddresses``)."""

    fns: int
    comps: int
    vrs: int
    size: int
    keep: tuple[object, ...]


def port_addresses(slaves: Sequence[SlaveProtocol], blocks: Sequence[PortBlock], call: RealCall) -> PlantPorts:
    """The addresses of ``call`` on each of ``slaves`` with its block (in-process slaves)."""
    fns = _pointers([s.function_address(call.value) for s in slaves])
    comps = _pointers([s.component_address for s in slaves])
    vrs = _pointers([ctypes.addressof(b._vr) for b in blocks])
    size = blocks[0].size if blocks else 0
    return PlantPorts(ctypes.addressof(fns), ctypes.addressof(comps), ctypes.addressof(vrs), size,
                      (fns, comps, vrs, tuple(blocks)))


class StepBatch:
    """``fmi2DoStep(t, h)`` on every one of ``slaves``, in order."""

    def __init__(self, lib: BatchLibrary, slaves: Sequence[SlaveProtocol]) -> None:
        self.lib, self.slaves, self.n = lib, tuple(slaves), len(slaves)
        if lib.step is not None:  # addresses exist for in-process slaves only
            self._fns = _pointers([s.function_address("fmi2DoStep") for s in self.slaves])
            self._comps = _pointers([s.component_address for s in self.slaves])
        self._status = (ctypes.c_int * max(self.n, 1))()

    def __call__(self, time: float, step: float) -> None:
        if self.lib.step is None:
            for slave in self.slaves:
                slave.do_step(time, step)
            return
        failed = self.lib.step(self.n, self._fns, self._comps, time, step, self._status)
        if failed >= 0:
            slave = self.slaves[failed]
            slave.time = time
            slave.check("fmi2DoStep", self._status[failed])


class LoopPhase(enum.IntEnum):
    """Where a point of :class:`NativeLoop` failed (``niswarm_loop.fail_phase``)."""

    OK = 0
    DO_STEP = 1
    GET_Y = 2
    Y_CHECK = 3  # a position not finite or near the bound: redo the point in Python
    SET_XI = 4
    GET_U = 5
    U_NOT_FINITE = 6
    SET_U = 7
    MEASURE = 8  # a MEASURED stage kernel's FMI call
    XI = 9
    COMMAND = 10
    INPUTS = 11  # a PLANT_INPUTS stage kernel's FMI call


class _KernelStruct(ctypes.Structure):
    _fields_ = [("fn", ctypes.c_void_p), ("state", ctypes.c_void_p)]


class _LoopStruct(ctypes.Structure):
    _fields_ = [("m", ctypes.c_size_t), ("n_out", ctypes.c_size_t),
                *((name, ctypes.c_void_p) for name in (
                    "plant_get", "plant_set", "plant_comp", "plant_out_vr", "plant_in_vr",
                    "ctrl_get", "ctrl_set", "ctrl_comp", "ctrl_in_vr", "ctrl_out_vr")),
                ("n_step", ctypes.c_size_t), ("step_fn", ctypes.c_void_p),
                ("step_comp", ctypes.c_void_p), ("indptr", ctypes.c_void_p),
                ("indices", ctypes.c_void_p), ("data", ctypes.c_void_p),
                ("t0", ctypes.c_double), ("h", ctypes.c_double), ("y_bound2", ctypes.c_double),
                ("last_out", ctypes.c_void_p),
                ("jacobi", ctypes.c_int),
                ("fail_phase", ctypes.c_int), ("fail_index", ctypes.c_int),
                ("fail_status", ctypes.c_int), ("fail_k", ctypes.c_long),
                ("pool", ctypes.c_void_p),
                ("n_stages", ctypes.c_size_t), ("stages", ctypes.c_void_p),
                ("last_meas", ctypes.c_void_p),
                ("n_command", ctypes.c_size_t), ("n_plant_command", ctypes.c_size_t),
                ("n_inputs", ctypes.c_size_t), ("command", ctypes.c_void_p),
                ("plant_command", ctypes.c_void_p), ("inputs", ctypes.c_void_p),
                ("xi", _KernelStruct), ("applied", ctypes.c_void_p), ("unguarded", ctypes.c_void_p),
                ("n_world", ctypes.c_size_t), ("world", ctypes.c_void_p)]


@dataclass(frozen=True, slots=True)
class LoopFailure:
    """The first failure of a :class:`NativeLoop` call: ``phase``, the agent (or, for a
    doStep, the slave in step order) ``index``, the FMI ``status`` and the point ``k``
    (for a doStep: the step's start point)."""

    phase: LoopPhase
    index: int
    status: int
    k: int


def callable_from_c(slave: SlaveProtocol) -> bool:
    """Whether the C loop may call ``slave``'s FMI functions directly: an in-process slave
    (:attr:`SlaveProtocol.in_process`, which :class:`Slave` and :class:`ProxySlave` both set)."""
    return slave.in_process


class NativeLoop:
    """Whole communication points in one C call (``niswarm_loop_run``): the exchange of
    the sequential or Jacobi algorithm and every slave's doStep, the same FMI calls in
    the same order as the Python reference path, with bit-identical arithmetic.

    Args:
        lib: a compiled :class:`BatchLibrary`.
        plant_out, plant_in, ctrl_in, ctrl_out: the four port batches (agent order).
        step: every slave's doStep, in step order.
        L_f: (m, m) sparse CSR formation Laplacian.
        t0, h: [s] t_k = t0 + k h.
        jacobi: Jacobi order (u read before xi is written) instead of sequential.
        position_bound: [m] a point where some ‖y_i‖ is not finite or within a relative
            1e-9 of this bound stops the call (``LoopPhase.Y_CHECK``) before anything is
            written, for the caller to redo on the reference path, whose guard decides.
        threads: threads stepping disjoint sets of agents (1: the caller's only; at most
            one per agent).  Every instance gets the same calls in the same order, so the
            results are bit-identical to one thread.  Call :meth:`close` when done.
        kernels: the stages' C kernels by signal, each list in stage order; with MEASURED
            kernels xi sums the measured positions, which :meth:`run` writes to ``meas``.
        applied: (m, 3) C-contiguous, the command each plant applies (written at every
            point; shared with the caller's Python path).
        unguarded: (m,) uint8, nonzero where a position is not checked (shared).

    Raises:
        ValueError: no compiled loop, a bad ``threads``, or threads that cannot start.
    """

    def __init__(self, lib: BatchLibrary, *, plant_out: RealBatch, plant_in: RealBatch,
                 ctrl_in: RealBatch, ctrl_out: RealBatch, step: StepBatch, L_f: object,
                 t0: float, h: float, jacobi: bool, threads: int = 1,
                 position_bound: float = math.inf,
                 kernels: Mapping[Signal, Sequence[NativeKernel]] | None = None,
                 applied: np.ndarray | None = None, unguarded: np.ndarray | None = None) -> None:
        if lib.loop is None:
            raise ValueError("NativeLoop needs a compiled BatchLibrary")
        if not 1 <= threads <= max(plant_out.n, 1):
            raise ValueError(f"'threads' must be in 1..{plant_out.n} (got {threads})")
        self._fn, self._stop = lib.loop, lib.pool_stop
        self.threads = threads
        self.m, self.n_out = plant_out.n, plant_out.k
        self._keep = (plant_out, plant_in, ctrl_in, ctrl_out, step)  # pointer arrays stay alive
        s = _LoopStruct()
        self._struct = s
        self.set_graph(L_f)
        s.m, s.n_out = self.m, self.n_out
        s.plant_get, s.plant_comp = _addr(plant_out._fns), _addr(plant_out._comps)
        s.plant_out_vr, s.plant_set = _addr(plant_out._vrs), _addr(plant_in._fns)
        s.plant_in_vr = _addr(plant_in._vrs)
        s.ctrl_set, s.ctrl_comp, s.ctrl_in_vr = (_addr(ctrl_in._fns), _addr(ctrl_in._comps),
                                                 _addr(ctrl_in._vrs))
        s.ctrl_get, s.ctrl_out_vr = _addr(ctrl_out._fns), _addr(ctrl_out._vrs)
        s.n_step, s.step_fn, s.step_comp = step.n, _addr(step._fns), _addr(step._comps)
        s.t0, s.h, s.jacobi = t0, h, int(jacobi)
        self.last_out = np.zeros((self.m, self.n_out))  # the plant outputs of the last point
        s.last_out = self.last_out.ctypes.data
        s.y_bound2 = (position_bound * (1.0 - 1e-9)) ** 2 if position_bound < 1e150 else math.inf
        kernels = dict(kernels or {})
        xi = kernels.get(Signal.XI, ())
        if len(xi) > 1:
            raise ValueError(f"at most one XI kernel (got {len(xi)})")
        self.kernels = tuple(k for sig in Signal for k in kernels.get(sig, ()))
        tables = {sig: (_KernelStruct * max(len(kernels.get(sig, ())), 1))(
            *((k.function, k.state) for k in kernels.get(sig, ()))) for sig in Signal}
        self._tables = tables
        s.n_stages, s.stages = len(kernels.get(Signal.MEASURED, ())), ctypes.addressof(tables[Signal.MEASURED])
        s.n_command, s.command = len(kernels.get(Signal.COMMAND, ())), ctypes.addressof(tables[Signal.COMMAND])
        s.n_plant_command = len(kernels.get(Signal.PLANT_COMMAND, ()))
        s.plant_command = ctypes.addressof(tables[Signal.PLANT_COMMAND])
        s.n_inputs, s.inputs = len(kernels.get(Signal.PLANT_INPUTS, ())), ctypes.addressof(tables[Signal.PLANT_INPUTS])
        s.n_world, s.world = len(kernels.get(Signal.WORLD, ())), ctypes.addressof(tables[Signal.WORLD])
        if xi:
            s.xi.fn, s.xi.state = xi[0].function, xi[0].state
        self.applied = applied if applied is not None else np.zeros((self.m, 3))
        if not (self.applied.flags.c_contiguous and self.applied.shape == (self.m, 3)
                and self.applied.dtype == np.float64):
            raise ValueError("'applied' must be a (m, 3) C-contiguous float64 array")
        s.applied = self.applied.ctypes.data
        self.unguarded = unguarded
        if unguarded is not None:
            if not (unguarded.flags.c_contiguous and unguarded.shape == (self.m,)
                    and unguarded.dtype == np.uint8):
                raise ValueError("'unguarded' must be a (m,) C-contiguous uint8 array")
            s.unguarded = unguarded.ctypes.data
        self.last_meas = np.zeros((self.m, 3))  # the measured positions of the last point
        s.last_meas = self.last_meas.ctypes.data
        self._struct_ptr = ctypes.addressof(s)
        if threads > 1 and lib.pool_start(self._struct_ptr, threads) != 0:
            raise ValueError(f"cannot start {threads} threads")

    def set_graph(self, L_f: object) -> None:
        """From the next call on, xi = ``L_f`` y + b (m, m sparse; summed in stored order,
        as scipy's csr_matvecs does)."""
        csr = L_f.tocsr()
        self._indptr = np.ascontiguousarray(csr.indptr, dtype=np.int32)
        self._indices = np.ascontiguousarray(csr.indices, dtype=np.int32)
        self._data = np.ascontiguousarray(csr.data, dtype=np.float64)
        s = self._struct
        s.indptr, s.indices = self._indptr.ctypes.data, self._indices.ctypes.data
        s.data = self._data.ctypes.data

    def close(self) -> None:
        """Stop the worker threads (idempotent)."""
        if self._struct.pool:
            self._stop(self._struct_ptr)

    def __del__(self) -> None:
        self.close()

    def run(self, k0: int, count: int, b: np.ndarray, out: np.ndarray, xi: np.ndarray,
            u: np.ndarray, meas: np.ndarray) -> tuple[int, LoopFailure | None]:
        """Points ``k0 .. k0 + count - 1`` (each preceded by every doStep from t_{k-1}).

        Args:
            b: (>= count, m, 3) C-contiguous L_tau r_k - L_f h_k per point.
            out: (>= count, m, n_out) plant outputs written per point (positions first).
            xi, u: (>= count, m, 3) controller inputs and commands written per point.
            meas: (>= count, m, 3) measured positions written per point (with stages).

        Returns:
            The number of points completed, and the failure that stopped the call (None).
        """
        for a, width in ((b, 3), (out, self.n_out), (xi, 3), (u, 3), (meas, 3)):
            if not (a.flags.c_contiguous and a.dtype == np.float64 and a.shape[0] >= count
                    and a.shape[1:] == (self.m, width)):
                raise ValueError(f"buffer of shape {a.shape} does not fit {count} points")
        for kernel in self.kernels:
            if kernel.prepare is not None:
                kernel.prepare(k0, count)
        done = int(self._fn(self._struct_ptr, k0, count, b.ctypes.data, out.ctypes.data,
                            xi.ctypes.data, u.ctypes.data, meas.ctypes.data))
        for kernel in self.kernels:
            if kernel.finish is not None:
                kernel.finish(k0, done)
        s = self._struct
        if s.fail_phase == LoopPhase.OK:
            return done, None
        failure = LoopFailure(LoopPhase(s.fail_phase), s.fail_index, s.fail_status, s.fail_k)
        for kernel in self.kernels:
            if kernel.stopped is not None:
                kernel.stopped(failure)
        return done, failure


def _addr(array: ctypes.Array) -> int:
    return ctypes.addressof(array)
