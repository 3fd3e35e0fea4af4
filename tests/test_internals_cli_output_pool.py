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


_EARLY_TERMINATE = textwrap.dedent("""
    import signal, sys, time
    import niswarm.viz._outputs as outputs

    def raising(signum, frame):  # what niswarm run's handler does: raise
        raise RuntimeError(f"parent's handler ran for signal {signum}")

    signal.signal(signal.SIGTERM, raising)
    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    initialise = outputs._ignore_sigint

    def late_initialiser():  # the worker still starting when the pool ends it
        time.sleep(1.0)
        initialise()

    outputs._ignore_sigint = late_initialiser
    pool = outputs.OutputPool(jobs=2, figures=False)
    try:
        with pool:
            assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before, "the mask was not restored"
            raise KeyboardInterrupt  # the pool terminates its workers (SIGTERM) before they initialised
    except KeyboardInterrupt:
        pass
    print("ended", flush=True)
""")


def test_workers_ended_before_their_initialiser_die_quietly() -> None:
    # A worker inherits the parent's Python handlers at fork; the pool's SIGTERM (terminate)
    # reached one still starting in the clean-clone CI of session 7 (a traceback from the
    # parent's handler in ForkPoolWorker-2).  Forked with the signals held, it must end
    # without running the parent's handler: nothing on stderr, and within the pool's join.
    proc = subprocess.run([sys.executable, "-c", _EARLY_TERMINATE], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "ended\n"
    assert proc.stderr == "", proc.stderr


_WORKER_STATE = textwrap.dedent("""
    import signal
    from niswarm.viz._outputs import OutputPool, _Job, OutputKind

    def state():
        return (sorted(int(s) for s in signal.pthread_sigmask(signal.SIG_BLOCK, [])),
                signal.getsignal(signal.SIGINT) == signal.SIG_IGN, signal.getsignal(signal.SIGTERM) == signal.SIG_DFL)

    with OutputPool(jobs=2, figures=False) as pool:
        answers = pool.run([_Job(OutputKind.PLOTS, state, ()), _Job(OutputKind.PLOTS, state, ())])
    print(repr(answers))
""")


def test_workers_run_with_their_own_dispositions_and_nothing_blocked() -> None:
    proc = subprocess.run([sys.executable, "-c", _WORKER_STATE], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == repr([([], True, True), ([], True, True)])
