"""``niswarm … | head`` stops quietly when the reader goes (issue 22), like coreutils.

The read end of the pipe is closed *before* the child starts, so its first write to
standard output fails with EPIPE every time (no race with the reader).  Expected: no
message at all on stderr and exit status 141 (128 + SIGPIPE, what a shell reports for
``seq 1000000 | head -1``'s ``seq``); the same command into an open pipe prints every case.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_CMD = [sys.executable, "-m", "niswarm.orchestrator.cli", "sweep", str(ROOT / "sweeps" / "sigma_h.toml"),
        "--list"]


def test_a_closed_pipe_exits_141_without_a_message() -> None:
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line is written
    try:
        done = subprocess.run(_CMD, stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert done.stderr == ""
    assert done.returncode == 141


def test_an_open_pipe_gets_every_case() -> None:
    done = subprocess.run(_CMD, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    cases = [line for line in done.stdout.splitlines() if line.startswith("case ")]
    assert done.stderr.strip().endswith(f": {len(cases)} valid case(s)"), done.stderr
    assert [c.split(":")[0] for c in cases] == [f"case {i}" for i in range(35)]  # 5 sigma x 7 h
