"""The README's two set-up commands: the test command is the one .ci/run runs."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_two_setup_commands_and_ci_runs_the_second() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    setup = readme.split("## Set up", 1)[1].split("\n## ", 1)[0]
    commands = re.findall(r"```sh\n(.*?)\n\s*```", setup, flags=re.S)
    assert len(commands) == 2, commands
    main_job, test_command = (c.strip() for c in commands)
    assert main_job.startswith("python -m pip install ") and "niswarm run scenarios/" in main_job
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert f"\n{test_command}\n" in ci
