"""docs/extending.md: the user-defined stage runs verbatim from the docs, through the public
API only (run_scenario(features=...)), and gives the numbers the page states: the biased
agent's true error settles at the bias (0.2 m), the others are unaffected."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_user_defined_stage_runs_verbatim() -> None:
    page = (ROOT / "docs" / "extending.md").read_text(encoding="utf-8")
    block = re.findall(r"```python\n(.*?)```", page, flags=re.S)[0]
    assert "_registry" not in block and "._" not in block.replace("self._", "")  # public names only
    proc = subprocess.run([sys.executable, "-c", block], cwd=ROOT, capture_output=True, text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    final = {name: (float(a), float(b)) for name, a, b in re.findall(
        r"(cf\d): final error ([0-9.]+) m ideal, ([0-9.]+) m with the fault", proc.stdout)}
    assert set(final) == {"cf1", "cf2"}
    assert final["cf1"][0] < 1e-3 and abs(final["cf1"][1] - final["cf1"][0]) < 1e-4  # unaffected
    assert final["cf2"][0] < 1e-3 and abs(final["cf2"][1] - 0.2) < 1e-3  # |e| = |bias| at rest
    assert "points biased: 2001" in proc.stdout  # every point of 20 s at h = 0.01 s, t = 0 included
    assert "loop: python - stage PositionBias has no C kernel" in proc.stdout
    # what the page says it prints is what it prints
    printed = re.search(r"It prints\n\n```\n(.*?)```", page, flags=re.S).group(1)
    assert printed == proc.stdout
