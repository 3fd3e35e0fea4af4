"""An FMU worker process: one FMU file and its instances, served over a pipe.

Forked by the launcher (``_launcher.py``) for an
:class:`~niswarm.orchestrator.master._proxy.FmuWorker`, running :func:`serve`.  It opens
the FMU with the adapter's own :class:`FmuUnit` and drives each instance through the
adapter's :class:`Slave`, so every FMI call here is exactly the call niswarm would make
in process.  It ignores SIGINT and SIGTERM (niswarm decides when a run stops) and dies
with the launcher (``PR_SET_PDEATHSIG``), which dies with niswarm, so a hung FMU never
outlives niswarm.
"""

from __future__ import annotations

import math
import signal
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ._launcher import die_with_parent
from ._slave import FmuError, FmuUnit, PortBlock, Slave
from ._wire import Channel, Op, Reply

__all__ = ["serve"]

_ID = struct.Struct("<I")
_ID_BLOCK = struct.Struct("<II")
_INSTANTIATE = struct.Struct("<IB")
_SETUP = struct.Struct("<Idd?")
_STEP = struct.Struct("<Idd")


class _Server:
    """Instances by id and their port blocks; one method per :class:`Op`."""

    def __init__(self, unit: FmuUnit) -> None:
        self.unit = unit
        self.slaves: dict[int, Slave] = {}
        self.blocks: dict[tuple[int, int], PortBlock] = {}
        self.handlers: dict[int, Callable[[bytes], bytes]] = {
            Op.NEW: self.new, Op.INSTANTIATE: self.instantiate, Op.SETUP: self.setup,
            Op.ENTER_INIT: self.simple(Slave.enter_initialization),
            Op.EXIT_INIT: self.simple(Slave.exit_initialization),
            Op.TERMINATE: self.simple(Slave.terminate), Op.FREE: self.free,
            Op.BLOCK: self.block, Op.SET: self.set, Op.GET: self.get, Op.STEP: self.step}

    def new(self, payload: bytes) -> bytes:
        (sid,) = _ID.unpack_from(payload)
        name = payload[_ID.size:].decode("utf-8")
        self.slaves[sid] = Slave(self.unit, instance_name=name)
        return b""

    def instantiate(self, payload: bytes) -> bytes:
        sid, logging = _INSTANTIATE.unpack(payload)
        self.slaves[sid].instantiate(logging=bool(logging))
        return b""

    def setup(self, payload: bytes) -> bytes:
        sid, start, stop, has_stop = _SETUP.unpack(payload)
        self.slaves[sid].setup(start_time=start, stop_time=stop if has_stop else None)
        return b""

    def simple(self, method: Callable[[Slave], None]) -> Callable[[bytes], bytes]:
        def handler(payload: bytes) -> bytes:
            method(self.slaves[_ID.unpack(payload)[0]])
            return b""
        return handler

    def free(self, payload: bytes) -> bytes:
        (sid,) = _ID.unpack(payload)
        self.slaves.pop(sid).free()
        for key in [k for k in self.blocks if k[0] == sid]:
            del self.blocks[key]
        return b""

    def block(self, payload: bytes) -> bytes:
        sid, bid = _ID_BLOCK.unpack_from(payload)
        names = payload[_ID_BLOCK.size:].decode("utf-8").split("\0")
        self.blocks[sid, bid] = PortBlock(names, self.unit.references(names))
        return b""

    def set(self, payload: bytes) -> bytes:
        sid, bid = _ID_BLOCK.unpack_from(payload)
        block = self.blocks[sid, bid]
        block.values[:] = np.frombuffer(payload, dtype="<f8", offset=_ID_BLOCK.size)
        self.slaves[sid].set_block(block)
        return b""

    def get(self, payload: bytes) -> bytes:
        sid, bid = _ID_BLOCK.unpack(payload)
        block = self.blocks[sid, bid]
        self.slaves[sid].get_block(block)
        return block.values.astype("<f8", copy=False).tobytes()

    def step(self, payload: bytes) -> bytes:
        sid, t, h = _STEP.unpack(payload)
        self.slaves[sid].do_step(t, h)
        return b""


def _fmu_error(exc: FmuError) -> bytes:
    time = math.nan if exc.time is None else float(exc.time)
    text = "\0".join((exc.instance, exc.call, str(exc)))
    return struct.pack("<d", time) + text.encode("utf-8", "replace")


def _answer(server: _Server, code: int, payload: bytes) -> tuple[int, bytes]:
    try:
        return Reply.OK, server.handlers[code](payload)
    except FmuError as exc:
        return Reply.FMU_ERROR, _fmu_error(exc)
    except Exception as exc:  # noqa: BLE001 - reported to niswarm, which decides
        return Reply.ERROR, f"{type(exc).__name__}: {exc}".encode("utf-8", "replace")


def serve(fmu: str, workdir: str, fd: int) -> None:
    """The worker's main: open ``fmu`` (reusing its extraction under ``workdir``), say
    READY, then answer requests on socket ``fd`` until niswarm closes it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()  # the launcher's child: ends when the launcher (and niswarm) ends
    channel = Channel(fd)
    try:
        unit = FmuUnit.open(Path(fmu), workdir=Path(workdir))
    except Exception as exc:  # noqa: BLE001 - unreadable or unsafe FMU: tell niswarm
        channel.send(Reply.ERROR, f"{type(exc).__name__}: {exc}".encode("utf-8", "replace"))
        return
    channel.send(Reply.READY)
    server = _Server(unit)
    try:
        while True:
            try:
                code, payload = channel.receive()
            except EOFError:
                return  # niswarm closed the socket: done
            channel.send(*_answer(server, code, payload))
    finally:
        for slave in server.slaves.values():  # niswarm went away without freeing them
            slave.free()
