"""The main job (README command 1) on a second run, stage by stage, before against after.

Run ``python benchmarks/main_job.py --baseline-python /path/to/old/venv/bin/python`` (the
"before" figures come from another installation of niswarm, e.g. ``git main``'s code in a
separate virtual environment), or without ``--baseline-python`` for this installation alone.

Each run is ``python -m niswarm.orchestrator.cli run SCENARIO --out DIR --replay
viser,meshcat --plots --report --verbose --quiet`` in a fresh process, as a user types it:
the first run of each installation is a warm-up (it fills the FMU build cache and the OS
file cache) and is not counted; then ``--repeats`` runs per installation, interleaved
(before, after, before, after, ...) so that a change in the machine's load hits both
alike.  Figures per installation are medians over the repeats:

* ``wall s``: the process's wall time, interpreter start to exit (what the user waits);
* ``CPU s``: user + system CPU time of the process and its worker processes;
* one row per stage ``--verbose`` prints (``imports`` ... ``report``; the "before"
  code printed no ``imports``, ``load``, ``check`` and ``total``): each stage's wall time
  inside the process.  The replays, plots and report run in parallel worker processes, so
  their rows overlap; ``outputs together`` is their common wall time.

``after / before`` is the ratio of the medians (< 1: faster).  The machine context (CPUs,
load average before and after) is printed first and last: on a shared machine compare
the ratios and the CPU column.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Measurement", "main", "measure", "parse_stages"]

ROOT = Path(__file__).resolve().parents[1]
_STAGE = re.compile(r"([a-z][a-z ]*?) (\d+\.\d+) s")
_RENAMED = {"replays and plots together": "outputs together"}  # what the "before" code printed


@dataclass(frozen=True, slots=True)
class Measurement:
    """One run of the main job: wall and CPU seconds, and the stages ``--verbose`` printed."""

    wall_s: float
    cpu_s: float
    stages: dict[str, float] = field(default_factory=dict)


def parse_stages(stdout: str) -> dict[str, float]:
    """The ``stage times:`` line of ``niswarm run --verbose`` as {stage: seconds}.

    Raises:
        ValueError: when the output has no such line.
    """
    line = next((x for x in stdout.splitlines() if x.startswith("stage times:")), None)
    if line is None:
        raise ValueError(f"no 'stage times:' line in the output:\n{stdout}")
    return {_RENAMED.get(name.strip(" ,;"), name.strip(" ,;")): float(seconds)
            for name, seconds in _STAGE.findall(line.removeprefix("stage times:"))}


def measure(python: str, scenario: Path, out: Path) -> Measurement:
    """Run the main job once with ``python`` into ``out``; its wall, CPU and stage times."""
    argv = [python, "-m", "niswarm.orchestrator.cli", "run", str(scenario), "--out", str(out),
            "--replay", "viser,meshcat", "--plots", "--report", "--verbose", "--quiet"]
    env = os.environ | {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    done = subprocess.run(argv, capture_output=True, text=True, env=env, cwd=ROOT, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {done.returncode}:\n{done.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Measurement(wall, cpu, parse_stages(done.stdout))


def _median(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def _table(results: dict[str, list[Measurement]]) -> list[str]:
    names = list(results)
    stages: list[str] = []
    for runs in results.values():
        for run in runs:
            stages += [s for s in run.stages if s not in stages]
    rows = [("wall s", [_median([r.wall_s for r in results[n]]) for n in names]),
            ("CPU s", [_median([r.cpu_s for r in results[n]]) for n in names])]
    rows += [(s, [_median([r.stages[s] for r in results[n] if s in r.stages]) for n in names]) for s in stages]
    head = f"{'':<18}" + "".join(f"{n:>10}" for n in names) + ("  after / before" if len(names) == 2 else "")
    lines = [head]
    for label, values in rows:
        text = f"{label:<18}" + "".join(f"{v:>10.2f}" if v == v else f"{'–':>10}" for v in values)
        if len(values) == 2 and values[0] == values[0] and values[1] == values[1] and values[0] > 0:
            text += f"  {values[1] / values[0]:>14.2f}"
        lines.append(text)
    return lines


def _context(label: str) -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"# {label}: CPUs {os.cpu_count()}, load average {load}"


def main(argv: list[str] | None = None) -> int:
    """Measure and print the table (see the module docstring); return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline-python", default=None,
                        help="python of an installation with the 'before' code (omit: 'after' only)")
    parser.add_argument("--python", default=sys.executable, help="python of the 'after' installation")
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "exp1.toml")
    parser.add_argument("--repeats", type=int, default=3, help="counted runs per installation (default 3)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"'--repeats' must be >= 1 (got {args.repeats})")
    pythons = ({"before": args.baseline_python} if args.baseline_python else {}) | {"after": args.python}
    print(_context("start"))
    print(f"# {args.scenario.name}: replay viser,meshcat, plots, report; second runs (one warm-up each), "
          f"{args.repeats} counted runs each, interleaved; medians")
    results: dict[str, list[Measurement]] = {name: [] for name in pythons}
    with tempfile.TemporaryDirectory(prefix="niswarm-main-job-") as tmp:
        for name, python in pythons.items():  # warm-up: FMU cache, file cache
            measure(python, args.scenario, Path(tmp) / name)
        for _ in range(args.repeats):
            for name, python in pythons.items():
                results[name].append(measure(python, args.scenario, Path(tmp) / name))
    for line in _table(results):
        print(line)
    print(_context("end"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
