"""Ctrl-C while ``niswarm run`` simulates, with the output workers already started (issue 13:
they start before the run so they import matplotlib meanwhile).

A terminal's Ctrl-C reaches every process of the foreground group: the workers must not
die of it with tracebacks of their own, the command must exit 130 with its one line, and
no worker may outlive it.  The driver replaces the run by a sleep that announces itself,
so SIGINT is sent only once the workers exist and the command is "simulating": no timing
assumption.  It also reports what the command's own process has imported by then: none of
matplotlib, viser and meshcat (the workers import them; in the parent they would delay
the run).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_DRIVER = textwrap.dedent("""
    import sys, time
    import niswarm.orchestrator._run as run_module

    def simulating(*args, **kwargs):
        heavy = sorted(m for m in ("matplotlib", "viser", "meshcat") if m in sys.modules)
        print("simulating; imported:", *heavy, flush=True)
        time.sleep(120)  # SIGINT interrupts the sleep: KeyboardInterrupt here

    run_module.run_scenario = simulating
    from niswarm.orchestrator.cli import main
    sys.exit(main(sys.argv[1:]))
""")


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_ctrl_c_during_the_run_ends_workers_quietly(tmp_path: Path) -> None:
    args = ["run", str(ROOT / "scenarios" / "exp1.toml"), "--out", str(tmp_path / "run"), "--plots",
            "--replay", "meshcat", "--report", "--jobs", "2"]
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)  # its own group: Ctrl-C as a terminal sends it
    try:
        # the viewing libraries load in the workers, not in the command's own process
        assert proc.stdout.readline().strip() == "simulating; imported:", proc.stderr.read()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert err == "niswarm: interrupted\n" and "Traceback" not in out
    deadline = time.monotonic() + 10.0
    while _group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _group_alive(proc.pid), "a worker outlived the command"
