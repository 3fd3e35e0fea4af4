"""Out-of-process FMUs: a worker process per FMU file, a proxy per instance.

FMUs are untrusted native code.  One that segfaults, aborts or calls ``exit()`` inside
niswarm's process takes niswarm (and the run's results) down with it; one that loops
forever ignores Ctrl-C.  A :class:`ProxySlave` has the interface of the in-process
:class:`~niswarm.orchestrator.master.Slave` (the execution and the algorithms need no
special case), but every FMI call is a request over a Unix socket to an
:class:`FmuWorker` process (``_worker.py``, forked by the per-process launcher in
``_launcher.py``), which makes the very same call through the adapter's own ``Slave``.  So (the
anchors are libcosim's proxy-fmu and fmpy's remoting):

- a worker that dies during a call raises :class:`FmuCrashed`, ``<instance> crashed
  (signal 11) at t = … s in fmi2DoStep`` (or ``(exit code 0)``: an FMU that calls
  ``exit(0)`` is a crash, not a success);
- a call that gets no answer within ``call_timeout`` seconds kills the worker and raises
  :class:`FmuCrashed` ``<instance> hung (no answer within … s) …``;
- Ctrl-C or SIGTERM while waiting for a worker kills it (it ignores both itself).

The execution turns either into a ``failed`` status and keeps what was recorded.  The
batched C loop cannot call into another process: when any slave is out of process the
execution uses the per-slave Python path (the reference path) for all of them.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import struct
from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path

import numpy as np

from ..scenario import DEFAULT_MEMORY_LIMIT, FmuProcess
from ._launcher import LauncherError, launcher
from ._slave import FmuError, FmuUnit, PortBlock, Slave, resolve_block
from ._slave_protocol import SlaveProtocol
from ._structure import FmuChoice
from ._wire import Channel, Op, Reply

__all__ = ["STARTUP_TIMEOUT", "FmuCrashed", "FmuWorker", "ProxySlave", "SlaveFactory"]

STARTUP_TIMEOUT = 60.0  # [s] for a forked worker to open its FMU
_MAX_PENDING = 64  # posted calls awaiting their replies, at most
_EXIT_WAIT = 5.0  # [s] for a worker whose pipe closed to be reaped
_ID = struct.Struct("<I")
_ID_BLOCK = struct.Struct("<II")


class FmuCrashed(FmuError):
    """An out-of-process FMU's worker died or hung during a call.

    Attributes:
        how: ``crashed (signal 11)``, ``crashed (exit code 0)`` or ``hung (no answer …)``.
        out_of_memory: whether the worker died at its memory limit (``memory_limit``).
    """

    def __init__(self, instance: str, call: str, time: float | None, how: str,
                 note: str = "", *, out_of_memory: bool = False) -> None:
        self.instance, self.call, self.time, self.how = instance, call, time, how
        self.out_of_memory = out_of_memory
        at = f" at t = {time:.6g} s" if time is not None else ""
        RuntimeError.__init__(self, f"{instance} {how}{at} in {call}{note}")


class _Relayed(FmuError):
    """An :class:`FmuError` raised in the worker, with its message unchanged."""

    def __init__(self, instance: str, call: str, time: float | None, message: str) -> None:
        self.instance, self.call, self.time = instance, call, time
        RuntimeError.__init__(self, message)


def _relayed(payload: bytes, instance: str, call: str, time: float | None) -> _Relayed:
    """The worker's FmuError (or, if the reply is malformed, one saying so)."""
    try:
        (t,) = struct.unpack_from("<d", payload)
        name, what, message = payload[8:].decode("utf-8", "replace").split("\0", 2)
    except (struct.error, ValueError):
        return _Relayed(instance, call, time, f"{instance}: {call} failed: malformed reply "
                                              "from its worker process")
    return _Relayed(name, what, None if math.isnan(t) else t, message)


_OUT_OF_MEMORY = 0.8  # a dead worker whose peak resident memory reached this share of its limit


def _bytes(n: float) -> str:
    return f"{n / 2**30:.3g} GiB" if n >= 2**30 else f"{n / 2**20:.3g} MiB"


def out_of_memory_note(peak: int, limit: int) -> str:
    """The words for a worker that ran out of memory."""
    return (f": out of memory (its worker process reached {_bytes(peak)} resident, "
            f"memory_limit = {_bytes(limit)})")


def _exit_text(returncode: int | None) -> tuple[str, str]:
    """(how, note) for a worker's exit status."""
    if returncode is None:
        return "crashed (no exit status)", ""
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = "unknown signal"
        return f"crashed (signal {-returncode})", f" ({name})"
    return f"crashed (exit code {returncode})", " (the FMU ended its process)"


class FmuWorker:
    """A worker process serving the instances of one FMU file.

    Args:
        fmu: the FMU file; workdir: the execution's work folder (the worker reuses the
            extraction made there).
        call_timeout: seconds a call may take before the worker is killed as hung.
        memory_limit: bytes of data the worker may hold (``RLIMIT_DATA``).

    Raises:
        FmuError: when no worker can be started.
    """

    def __init__(self, fmu: Path, *, workdir: Path, call_timeout: float,
                 memory_limit: int = DEFAULT_MEMORY_LIMIT) -> None:
        self.fmu, self.call_timeout = Path(fmu), float(call_timeout)
        self.memory_limit = int(memory_limit)
        self._launcher = launcher()
        try:
            fd, self.pid = self._launcher.start_worker(str(self.fmu), str(workdir), self.memory_limit)
        except LauncherError as exc:
            raise FmuError(self.fmu.name, "start worker process", None, str(exc)) from exc
        self._channel = Channel(fd)
        self._ready = False
        self._pending: deque[tuple[str, str, float | None]] = deque()  # unanswered requests
        self.exitcode: int | None = None  # once reaped
        self.peak_memory = 0  # [B] its peak resident memory, once reaped
        self.failure: FmuError | None = None  # set once the worker is unusable
        self.users = 0  # live proxies
        self._ids = 0  # instance ids handed out (never reused)

    def new_id(self) -> int:
        """A fresh instance id (a proxy's name for its instance in the worker)."""
        self._ids += 1
        self.users += 1
        return self._ids

    @property
    def alive(self) -> bool:
        return self.failure is None and not self._channel.closed

    # ------------------------------------------------------------------ requests
    def request(self, op: Op, payload: bytes, *, instance: str, call: str,
                time: float | None) -> bytes:
        """One call: send ``op``, wait for its reply (and any earlier one), return its payload.

        Raises:
            FmuCrashed: the worker died, hung, or died earlier.
            FmuError: this or an earlier posted call failed in the worker (the in-process
                message, naming that call).
        """
        self.post(op, payload, instance=instance, call=call, time=time)
        return self.flush()

    def post(self, op: Op, payload: bytes, *, instance: str, call: str,
             time: float | None) -> None:
        """Send ``op`` without waiting; its reply is checked by the next :meth:`flush`
        (or :meth:`request`).  Pipelined calls of different workers run in parallel."""
        if not self.alive:
            raise self.failure or FmuCrashed(instance, call, time, "not running")
        if len(self._pending) >= _MAX_PENDING:  # else both sides could block on full sockets
            self.flush()
        self._pending.append((instance, call, time))
        with self._guard():
            if not self._ready:
                self._expect_ready()
            self._channel.send(op, payload)

    def flush(self) -> bytes:
        """Wait for every posted call's reply, in order; the last reply's payload.

        Raises:
            FmuCrashed, FmuError: as :meth:`request`, for the first call that failed.
        """
        body, error = b"", None
        with self._guard():
            while self._pending:
                code, body = self._channel.receive(self.call_timeout)
                instance, call, time = self._pending.popleft()
                if code != Reply.OK and error is None:
                    error = (_relayed(body, instance, call, time) if code == Reply.FMU_ERROR else
                             self._worker_error(instance, call, time, body))
        if error is not None:
            raise error
        return body

    @contextlib.contextmanager
    def _guard(self) -> Iterator[None]:
        """Turn a dead, hung or interrupted exchange into :class:`FmuCrashed`, attributed
        to the oldest unanswered call (the one the worker was in)."""
        done = False
        try:
            yield
            done = True
        except (BrokenPipeError, ConnectionResetError, EOFError):
            raise self._dead(*self._oldest()) from None
        except TimeoutError:
            self.kill()
            self.failure = FmuCrashed(*self._oldest(),
                                      f"hung (no answer within {self.call_timeout:g} s)",
                                      "; its worker process was killed")
            raise self.failure from None
        finally:
            if not done and self.failure is None:  # Ctrl-C, SIGTERM: the replies are lost
                self.kill()
                self.failure = FmuCrashed(*self._oldest(), "stopped",
                                          " (interrupted while waiting)")

    def _worker_error(self, instance: str, call: str, time: float | None, body: bytes) -> FmuError:
        """An exception in the worker's own code (a MemoryError: it reached its limit)."""
        text = body.decode("utf-8", "replace")
        if text.startswith("MemoryError"):
            return FmuCrashed(instance, call, time, "failed", f" ({text}): out of memory "
                              f"(memory_limit = {_bytes(self.memory_limit)})", out_of_memory=True)
        return FmuError(instance, call, time, text)

    def _oldest(self) -> tuple[str, str, float | None]:
        return self._pending[0] if self._pending else (self.fmu.name, "FMI call", None)

    def _expect_ready(self) -> None:
        code, body = self._channel.receive(STARTUP_TIMEOUT)
        if code != Reply.READY:
            instance = self._oldest()[0]
            self.failure = FmuError(instance, "open FMU (worker process)", None,
                                    body.decode("utf-8", "replace"))
            self.kill()
            raise self.failure
        self._ready = True

    def _dead(self, instance: str, call: str, time: float | None) -> FmuCrashed:
        self._channel.close()
        how, note = _exit_text(self._reap(_EXIT_WAIT))
        oom = self.peak_memory >= _OUT_OF_MEMORY * self.memory_limit
        if oom:
            note += out_of_memory_note(self.peak_memory, self.memory_limit)
        self.failure = FmuCrashed(instance, call, time, how, note, out_of_memory=oom)
        return self.failure

    def _reap(self, timeout: float) -> int | None:
        if self.exitcode is None:
            try:
                self.exitcode, self.peak_memory = self._launcher.reap(self.pid, timeout)
            except LauncherError:
                return None
        return self.exitcode

    # ------------------------------------------------------------------ life cycle
    def kill(self) -> None:
        """End the worker now (SIGKILL) and close the pipe."""
        if self.exitcode is None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)  # a zombie until reaped: the pid is not reused
        self.close()

    def close(self) -> None:
        """Close the pipe (a live worker frees its instances and exits) and reap it
        (idempotent)."""
        self._channel.close()
        self._reap(_EXIT_WAIT)


class ProxySlave:
    """One FMU instance in an :class:`FmuWorker`; a :class:`SlaveProtocol` like :class:`Slave`.

    Args:
        worker: the process that holds the instance.
        unit: the FMU (opened in niswarm's process too, for names and references).
        instance_name: e.g. ``cf1.plant``; ports: niswarm port -> FMU variable.
    """

    def __init__(self, worker: FmuWorker, unit: FmuUnit, *, instance_name: str,
                 ports: Mapping[str, str] | None = None) -> None:
        self.unit, self.name, self.time = unit, instance_name, None
        self._worker, self._ports = worker, dict(ports or {})
        self._id = worker.new_id()
        self._blocks: dict[int, tuple[PortBlock, int]] = {}
        self._freed = False
        self._call(Op.NEW, _ID.pack(self._id) + instance_name.encode("utf-8"), "load FMU")

    @property
    def in_process(self) -> bool:
        """False: the instance lives in a worker process (:class:`SlaveProtocol`)."""
        return False

    def _call(self, op: Op, payload: bytes, call: str) -> bytes:
        return self._worker.request(op, payload, instance=self.name, call=call, time=self.time)

    # ------------------------------------------------------------------ names
    def variable_name(self, port: str) -> str:
        """The FMU's variable for a niswarm port (identity unless mapped)."""
        return self._ports.get(port, port)

    def block(self, ports: Sequence[str]) -> PortBlock:
        """A port block, known to the worker too (see :meth:`Slave.block`)."""
        names = [self.variable_name(p) for p in ports]
        block = resolve_block(self.unit, ports, names, instance=self.name, time=self.time)
        bid = len(self._blocks)
        self._call(Op.BLOCK, _ID_BLOCK.pack(self._id, bid) + "\0".join(names).encode("utf-8"),
                   "resolve ports")
        self._blocks[id(block)] = (block, bid)  # holds the block: its id stays unique
        return block

    def _bid(self, block: PortBlock) -> int:
        entry = self._blocks.get(id(block))
        if entry is None or entry[0] is not block:
            raise ValueError(f"{self.name}: this port block was not made by this slave")
        return entry[1]

    def check(self, call: str, status: int) -> None:
        """Raise :class:`FmuError` when ``status`` is above fmi2Warning (:meth:`Slave.check`;
        the worker already checks every call it makes)."""
        if status > 1:
            raise FmuError(self.name, call, self.time, f"status {status}")

    # ------------------------------------------------------------------ no in-process addresses
    def function_address(self, name: str) -> int:
        raise FmuError(self.name, "batch", self.time, "runs out of process: no function address")

    @property
    def component_address(self) -> int:
        raise FmuError(self.name, "batch", self.time, "runs out of process: no component address")

    # ------------------------------------------------------------------ life cycle
    def instantiate(self, *, logging: bool = False) -> None:
        self._call(Op.INSTANTIATE, struct.pack("<IB", self._id, int(logging)), "fmi2Instantiate")

    def setup(self, *, start_time: float, stop_time: float | None = None) -> None:
        self.time = start_time
        self._call(Op.SETUP, struct.pack("<Idd?", self._id, start_time, stop_time or 0.0,
                                         stop_time is not None), "fmi2SetupExperiment")

    def set_reals(self, values: Mapping[str, float]) -> None:
        """Set variables by niswarm port/parameter name (initialisation; not per step)."""
        if not values:
            return
        block = self.block(list(values))
        block.values[:] = [float(v) for v in values.values()]
        self.set_block(block)

    def enter_initialization(self) -> None:
        self._call(Op.ENTER_INIT, _ID.pack(self._id), "fmi2EnterInitializationMode")

    def exit_initialization(self) -> None:
        self._call(Op.EXIT_INIT, _ID.pack(self._id), "fmi2ExitInitializationMode")

    def terminate(self) -> None:
        self._call(Op.TERMINATE, _ID.pack(self._id), "fmi2Terminate")

    def free(self) -> None:
        """Free the instance; the last one freed closes the worker.  Never raises."""
        if self._freed:
            return
        self._freed = True
        if self._worker.alive:
            try:
                self._call(Op.FREE, _ID.pack(self._id), "fmi2FreeInstance")
            except FmuError:
                pass  # the run's status already says what failed
        self._worker.users -= 1
        if self._worker.users <= 0 and self._worker.alive:
            self._worker.close()

    # ------------------------------------------------------------------ per step
    def set_block(self, block: PortBlock) -> None:
        self._call(Op.SET, _ID_BLOCK.pack(self._id, self._bid(block))
                   + block.values.astype("<f8", copy=False).tobytes(), "fmi2SetReal")

    def get_block(self, block: PortBlock) -> None:
        reply = self._call(Op.GET, _ID_BLOCK.pack(self._id, self._bid(block)), "fmi2GetReal")
        block.values[:] = np.frombuffer(reply, dtype="<f8")

    def do_step(self, time: float, step: float) -> None:
        """Posted (not awaited): the execution waits for every worker's steps at once
        (:meth:`SlaveFactory.flush`), so workers step in parallel; a failure is raised
        there, at the same communication point as in process."""
        self.time = time
        self._worker.post(Op.STEP, struct.pack("<Idd", self._id, time, step),
                          instance=self.name, call="fmi2DoStep", time=time)


class SlaveFactory:
    """Makes each instance in process or in a worker, as its :class:`FmuChoice` says; one
    worker per FMU file (and call timeout), shared by that FMU's instances.

    Args:
        workdir: the execution's work folder.  A worker opens its FMU beside the unit's
            extraction (``unit.unzip_dir.parent``: this folder, or the folder of the
            :class:`FmuUnitCache` that opened it), finds it complete there and reuses it.
    """

    def __init__(self, workdir: Path) -> None:
        self.workdir = workdir
        self._workers: dict[tuple[Path, float, int], FmuWorker] = {}

    @property
    def out_of_process(self) -> bool:
        """Whether any instance made so far runs in a worker."""
        return bool(self._workers)

    def make(self, unit: FmuUnit, choice: FmuChoice, instance_name: str, *,
             memory: object | None = None) -> SlaveProtocol:
        """An instance of ``unit`` named ``instance_name`` (not yet instantiated); ``memory``:
        the execution's instance arena, used in process for an FMU whose ``choice.arena``
        says it is one of niswarm's own."""
        if choice.process is FmuProcess.IN:
            return Slave(unit, instance_name=instance_name, ports=choice.ports,
                         memory=memory if choice.arena else None)
        key = (unit.path, choice.call_timeout, choice.memory_limit)
        worker = self._workers.get(key)
        if worker is None or not worker.alive:
            # the worker opens the FMU where the unit was extracted (this run's folder, or an
            # FmuUnitCache's shared by a sweep task's cases), so it reuses that extraction
            worker = self._workers[key] = FmuWorker(unit.path, workdir=unit.unzip_dir.parent,
                                                    call_timeout=choice.call_timeout,
                                                    memory_limit=choice.memory_limit)
        return ProxySlave(worker, unit, instance_name=instance_name, ports=choice.ports)

    def flush(self) -> None:
        """Wait for every worker's posted calls (the steps); raise the first failure."""
        for worker in self._workers.values():
            if worker.alive:
                worker.flush()

    def close(self) -> None:
        """Stop every worker (after the instances are freed; idempotent)."""
        for worker in self._workers.values():
            worker.close()
