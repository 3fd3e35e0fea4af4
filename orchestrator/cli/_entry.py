"""The ``niswarm`` console entry point: tiny, so Ctrl-C is handled from the first instant.

Python turns SIGINT into :class:`KeyboardInterrupt`.  Every heavy module (numpy, scipy,
pydantic, the subcommands) is imported inside :func:`main`'s ``try``, so an interrupt
while they load (≈ 1 s) exits 130 with one line, like an interrupt during a run, instead
of a traceback.  This module imports nothing but the standard library's ``os``, ``sys`` and
``time``; ``niswarm.orchestrator`` and ``niswarm.orchestrator.cli`` resolve their names
lazily for the same reason.

One BLAS thread: niswarm's matrices are tiny (the certificate's ≤ 30 × 30 blocks), and on
a 2-core machine OpenBLAS threads oversubscribe them — measured: the certificate at a
failure's detection took 7.1 s with the default threads and 0.65 s with one.  The
environment is set before numpy loads, unless the user set it (``OPENBLAS_NUM_THREADS``,
``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence

__all__ = ["EXIT_INTERRUPTED", "main"]

EXIT_INTERRUPTED = 130  # 128 + SIGINT, what shells report for a Ctrl-C


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``niswarm`` command line; return the exit code.

    ``validate`` exits with the number of problems (capped at 255); Ctrl-C at any point,
    the imports included, exits 130 with one line; an unexpected error prints one line
    naming it (set ``NISWARM_TRACEBACK=1`` for the traceback) and exits 70.
    """
    started = time.perf_counter()
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(name, "1")
    try:
        from ._main import run_command_line
    except KeyboardInterrupt:
        print("niswarm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    return run_command_line(argv, started=started)
