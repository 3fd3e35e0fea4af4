"""docs/api.md: its complete example runs verbatim, and the public API stays public."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _python_blocks(markdown: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", markdown, flags=re.S)


def test_api_example_runs_verbatim() -> None:
    block = _python_blocks((ROOT / "docs" / "api.md").read_text(encoding="utf-8"))[0]
    proc = subprocess.run([sys.executable, "-c", block], cwd=ROOT, capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    settle = float(re.search(r"settled below 5 cm at t = ([0-9.]+) s", out).group(1))
    assert 0.0 < settle < 25.0  # Exp 1 settles within its static segment
    assert "('cf1', 'cf2', 'cf3', 'cf4') (4001, 4, 3)" in out
    assert "MB of self-contained HTML" in out


_PRIVATE = re.compile(r"^\s*(?:from|import)\s+niswarm\.[\w.]*\._\w+", re.M)
_PRIVATE_NAMED = re.compile(r"[\"']niswarm\.[\w.]*\._\w+")


def test_no_private_imports_outside_internals_tests() -> None:
    """Tests (except tests/test_internals_*.py), benchmarks and other packages import only
    public names: a ``niswarm.x._module`` import anywhere else is a failure."""
    offenders = []
    files = [*ROOT.glob("tests/*.py"), *ROOT.glob("benchmarks/*.py"),
             *ROOT.glob("models/**/*.py"), *ROOT.glob("fmus/**/*.py"),
             *ROOT.glob("orchestrator/**/*.py"), *ROOT.glob("viz/**/*.py")]
    for path in files:
        if path.name.startswith("test_internals_") or path == Path(__file__).resolve():
            continue
        text = path.read_text(encoding="utf-8")
        package = path.relative_to(ROOT).parts[0]
        for match in [*_PRIVATE.finditer(text), *_PRIVATE_NAMED.finditer(text)]:
            name = match.group(0).strip().split()[-1].strip("\"'")
            own = {"models": "niswarm.models", "fmus": "niswarm.fmus",
                   "orchestrator": "niswarm.orchestrator", "viz": "niswarm.viz"}.get(package)
            if own and name.startswith(own + "."):
                continue  # a package's own private modules
            offenders.append(f"{path.relative_to(ROOT)}: {name}")
    assert not offenders, offenders


def test_version_everywhere() -> None:
    from importlib import metadata

    import niswarm
    import niswarm.orchestrator

    assert niswarm.__version__ == niswarm.orchestrator.__version__ == metadata.version("niswarm")
    proc = subprocess.run([sys.executable, "-m", "niswarm.orchestrator.cli", "--version"],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and proc.stdout.strip() == f"niswarm {metadata.version('niswarm')}"
