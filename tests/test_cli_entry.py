"""The ``niswarm`` entry point handles Ctrl-C from its first instant (issue 13).

Importing the command line (numpy, scipy, pydantic, the subcommands) takes about a second;
a Ctrl-C then used to print a traceback.  The test makes that import block on purpose (a
meta-path finder that announces itself and sleeps when ``niswarm.models`` is looked up),
sends SIGINT only once the child says it is blocked there, and expects exit code 130 with
the one-line message: no timing assumption, so it cannot be flaky.  The same finder also
proves the entry module is light: were ``niswarm.models`` imported by
``from niswarm.orchestrator.cli import main`` (what the console script runs) rather than
inside ``main()``, the SIGINT would land outside ``main`` and print a traceback.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

_DRIVER = textwrap.dedent("""
    import sys, time

    class BlockHeavyImport:
        def find_spec(self, name, path=None, target=None):
            if name == "niswarm.models":
                print("blocked in the import of niswarm.models", flush=True)
                time.sleep(120)  # SIGINT interrupts the sleep: KeyboardInterrupt here
            return None

    sys.meta_path.insert(0, BlockHeavyImport())
    from niswarm.orchestrator.cli import main  # what the console script does
    sys.exit(main(sys.argv[1:]))
""")


def _interrupt_when_blocked(args: list[str]) -> subprocess.CompletedProcess[str]:
    env = os.environ | {"PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER, *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()  # returns once the child is inside the blocking import
        assert line.strip() == "blocked in the import of niswarm.models", (line, proc.stderr.read())
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return subprocess.CompletedProcess(proc.args, proc.returncode, line + out, err)


@pytest.mark.parametrize("args", [["run", "scenarios/exp1.toml"], ["--help"]])
def test_ctrl_c_during_the_imports_exits_130_with_one_line(args: list[str]) -> None:
    done = _interrupt_when_blocked(args)
    assert done.returncode == 130, done.stderr
    assert done.stderr == "niswarm: interrupted\n"
    assert "Traceback" not in done.stdout + done.stderr


def test_the_entry_point_imports_nothing_heavy() -> None:
    """``from niswarm.orchestrator.cli import main`` loads no numpy, scipy, pydantic or niswarm
    sub-package (what is imported before ``main()`` runs cannot be interrupted cleanly)."""
    code = ("import sys; from niswarm.orchestrator.cli import main; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "{'numpy', 'scipy', 'pydantic', 'fmpy', 'casadi'} or (m.startswith('niswarm.') and "
            "m != 'niswarm.orchestrator' and not m.startswith('niswarm.orchestrator.cli'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
