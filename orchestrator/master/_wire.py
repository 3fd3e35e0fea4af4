"""The protocol between niswarm and an FMU worker process (``_proxy`` / ``_worker``).

Messages travel as whole byte strings over a ``multiprocessing`` pipe (``send_bytes`` /
``recv_bytes``): one code byte, then a fixed ``struct`` payload of little-endian numbers
and UTF-8 text — never pickles: the worker runs untrusted native code, so nothing it
sends is executed or unpickled by the master.  One request, one reply, in order.
"""

from __future__ import annotations

import enum

__all__ = ["MAX_REPLY", "Op", "Reply"]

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
