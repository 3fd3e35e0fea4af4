"""The repository passes ``ruff check`` with the configuration in pyproject.toml ([tool.ruff])."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_check_reports_no_findings() -> None:
    # ruff is in the `test` extra: a missing ruff is a broken environment, not a reason to skip
    assert importlib.util.find_spec("ruff") is not None, (
        "ruff is not installed for this interpreter; install the test extra (pip install -e '.[test]')")
    proc = subprocess.run([sys.executable, "-m", "ruff", "check", "."], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, f"ruff check . found problems:\n{proc.stdout}{proc.stderr}"
