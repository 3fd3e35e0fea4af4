"""Batched FMI calls: one phase of a communication point on many slaves at once.

Part of the FMU adapter (with ``_slave.py`` and ``_fmi2.py``): at every communication point the master
makes the same call on every instance.  :class:`RealBatch` (``fmi2SetReal`` /
``fmi2GetReal`` of one port block on n slaves) and :class:`StepBatch` (``fmi2DoStep``)
do that through a small C loop (``c/niswarm_batch.c``, compiled once per execution into
its work folder), one ctypes call per phase instead of one per instance.  When no C
compiler is available, the same classes loop in Python over the same function pointers.
Either way every status passes :meth:`Slave.check` (the one checkpoint).
"""

from __future__ import annotations

import ctypes
import enum
import os
import shutil
import subprocess
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from ._slave import PortBlock, Slave

__all__ = ["BatchLibrary", "RealCall", "RealBatch", "StepBatch"]

_WARNING = 1


class RealCall(enum.Enum):
    SET = "fmi2SetReal"
    GET = "fmi2GetReal"


class BatchLibrary:
    """The compiled batch loops, or ``None`` members when no compiler is available."""

    def __init__(self, real: ctypes._CFuncPtr | None, step: ctypes._CFuncPtr | None) -> None:
        self.real, self.step = real, step

    @property
    def compiled(self) -> bool:
        return self.real is not None

    @classmethod
    def build(cls, workdir: Path) -> "BatchLibrary":
        """Compile ``niswarm_batch.c`` into ``workdir``; fall back to Python loops if that fails."""
        cc = os.environ.get("CC", "gcc").split()
        if shutil.which(cc[0]) is None:
            return cls(None, None)
        source = resources.files("niswarm.orchestrator.master").joinpath("c/niswarm_batch.c")
        lib_path = Path(workdir) / "libniswarm_batch.so"
        with resources.as_file(source) as src:
            proc = subprocess.run([*cc, "-shared", "-fPIC", "-O2", str(src), "-o", str(lib_path)],
                                  capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            return cls(None, None)
        lib = ctypes.CDLL(str(lib_path))
        real, step = lib.niswarm_batch_real, lib.niswarm_batch_step
        real.restype = step.restype = ctypes.c_int
        real.argtypes = [ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                         ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p]
        step.argtypes = [ctypes.c_size_t, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double,
                         ctypes.c_double, ctypes.c_void_p]
        return cls(real, step)


def _pointers(items: Sequence[int]) -> ctypes.Array:
    return (ctypes.c_void_p * len(items))(*items)


class RealBatch:
    """One port block (same ports) on each of ``slaves``; ``values`` is (n, k), C order."""

    def __init__(self, lib: BatchLibrary, call: RealCall, slaves: Sequence[Slave],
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

    def __call__(self) -> None:
        if self.lib.real is not None:
            failed = self.lib.real(self.n, self._fns, self._comps, self._vrs, self.k,
                                   self._values_ptr, self._status)
            if failed >= 0:
                self.slaves[failed].check(self.call_kind.value, self._status[failed])
            return
        for i, (slave, block) in enumerate(zip(self.slaves, self._blocks)):
            if self.call_kind is RealCall.SET:
                block.values[:] = self.values[i]
                slave.set_block(block)
            else:
                slave.get_block(block)
                self.values[i] = block.values


class StepBatch:
    """``fmi2DoStep(t, h)`` on every one of ``slaves``, in order."""

    def __init__(self, lib: BatchLibrary, slaves: Sequence[Slave]) -> None:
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
