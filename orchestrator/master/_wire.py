"""The protocol between niswarm and an FMU worker process (``_proxy`` / ``_worker``).

Messages travel over a Unix socket as a header ``<BI`` (code, payload length) and the
payload: fixed ``struct`` layouts of little-endian numbers and UTF-8 text — never pickles:
the worker runs untrusted native code, so nothing it sends is executed or unpickled by
niswarm.  Every request gets one reply, in order; requests may be sent before the
replies to earlier ones are read (pipelined).
"""

from __future__ import annotations

import enum
import math
import os
import select
import struct
import time

__all__ = ["HEADER", "MAX_REPLY", "Channel", "Op", "Reply"]

HEADER = struct.Struct("<BI")

MAX_REPLY = 64 << 20  # [bytes] a longer reply is a protocol violation


class Op(enum.IntEnum):
    """Requests, master -> worker (payload layout in the comment)."""

    NEW = 1          # <I id> + instance name
    INSTANTIATE = 2  # <IB id, logging>
    SETUP = 3        # <Idd? id, start, stop, has_stop>
    ENTER_INIT = 4   # <I id>
    EXIT_INIT = 5    # <I id>
    TERMINATE = 6    # <I id>
    FREE = 7         # <I id>
    BLOCK = 8        # <II id, block> + variable names joined by NUL
    SET = 9          # <II id, block> + k doubles
    GET = 10         # <II id, block>          -> reply: k doubles
    STEP = 11        # <Idd id, t, h>


class Reply(enum.IntEnum):
    """Replies, worker -> master."""

    OK = 0           # payload: the result, if any
    FMU_ERROR = 1    # <d time or NaN> + instance NUL call NUL message (an FmuError)
    ERROR = 2        # message (anything else that went wrong in the worker)
    READY = 3        # the worker has opened its FMU


class Channel:
    """Framed messages on a socket file descriptor, read through a buffer (several
    messages may arrive in one read).  Owns ``fd``: :meth:`close` closes it."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self._buffer = bytearray()
        self._poll = select.poll()
        self._poll.register(fd, select.POLLIN)

    @property
    def closed(self) -> bool:
        return self.fd < 0

    def send(self, code: int, payload: bytes = b"") -> None:
        """Write one message (all of it; BrokenPipeError when the peer is gone)."""
        data = memoryview(HEADER.pack(code, len(payload)) + payload)
        while data:
            data = data[os.write(self.fd, data):]

    def receive(self, timeout: float | None = None) -> tuple[int, bytes]:
        """The next message (code, payload).

        Raises:
            TimeoutError: nothing complete within ``timeout`` s (None: wait for ever).
            EOFError: the peer closed its end (or sent a message longer than MAX_REPLY).
        """
        deadline = None if timeout is None else time_now() + timeout
        while True:
            if len(self._buffer) >= HEADER.size:
                code, size = HEADER.unpack_from(self._buffer)
                if size > MAX_REPLY:
                    raise EOFError("message too long")
                end = HEADER.size + size
                if len(self._buffer) >= end:
                    payload = bytes(self._buffer[HEADER.size:end])
                    del self._buffer[:end]
                    return code, payload
            if deadline is not None:
                left = deadline - time_now()
                if left <= 0 or not self._poll.poll(max(1, math.ceil(left * 1000))):
                    if time_now() >= deadline:
                        raise TimeoutError
                    continue
            chunk = os.read(self.fd, 1 << 16)
            if not chunk:
                raise EOFError("peer closed")
            self._buffer += chunk

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def time_now() -> float:
    """Monotonic seconds (for deadlines)."""
    return time.monotonic()
