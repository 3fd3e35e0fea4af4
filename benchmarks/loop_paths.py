"""Loop wall time of every shipped scenario: the default step loop against the Python
reference path and against the ideal ``exp1`` loop, in one invocation.

Run ``python benchmarks/loop_paths.py`` (about a minute on 2 cores), ``--repeats 3`` for
the best of three, ``--monte-carlo 20`` to add a Monte Carlo of ``exp1_hardware`` over
noise seeds (cases per minute on the default loop and on the Python path, which is where
every hardware-like scenario ran before the stage redesign, issue 18).

Columns: ``loop s`` is the stepping loop's wall time (``run.json["loop_wall_time_s"]``,
instantiation excluded) on the default loop (``path``); ``python s`` the same scenario
forced onto the Python reference path; ``/python`` their ratio; ``/exp1`` the default loop
time over the ideal ``exp1`` default loop time (the issue's goal: <= 1.5 for every
hardware-like scenario).  The machine's load average is printed first: on a shared
machine the ratios are what to read.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from niswarm.orchestrator import AlgorithmKind, LoopPath, load_scenario, run_scenario

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("exp1", "exp1_hardware", "exp1_decentralised", "exp2", "exp2_hardware", "exp2_failure")


def _loop_time(loaded: object, loop: LoopPath | None, repeats: int) -> tuple[float, str, list[str]]:
    best, path, reasons = float("inf"), "", []
    for _ in range(repeats):
        r = run_scenario(loaded, loop=loop, algorithm=AlgorithmKind.SEQUENTIAL)
        if not r.completed:
            raise SystemExit(f"{loaded.scenario.name}: {r.status}")
        best = min(best, r.run_info["loop_wall_time_s"])
        path, reasons = r.run_info["loop_path"], r.run_info["loop_path_reasons"]
    return best, path, reasons


def _monte_carlo(cases: int, loop: LoopPath | None) -> float:
    """Cases per minute of ``exp1_hardware`` over ``cases`` seeds, one process, in memory."""
    loaded = load_scenario(ROOT / "scenarios" / "exp1_hardware.toml")
    t0 = time.perf_counter()
    for seed in range(cases):
        sc = loaded.scenario.model_copy(update={"seed": seed})
        r = run_scenario(type(loaded)(sc, loaded.source, loaded.text), loop=loop)
        if not r.completed:
            raise SystemExit(f"seed {seed}: {r.status}")
    return 60.0 * cases / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--monte-carlo", type=int, default=0, metavar="CASES")
    args = parser.parse_args()
    print(f"cpus {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    rows = []
    for name in SCENARIOS:
        loaded = load_scenario(ROOT / "scenarios" / f"{name}.toml")
        default, path, reasons = _loop_time(loaded, None, args.repeats)
        python, _, _ = _loop_time(loaded, LoopPath.PYTHON, args.repeats)
        rows.append((name, path, default, python, reasons))
    ideal = rows[0][2]
    print(f"{'scenario':20s} {'path':12s} {'loop s':>8s} {'python s':>9s} {'/python':>8s} {'/exp1':>6s}")
    for name, path, default, python, _ in rows:
        print(f"{name:20s} {path:12s} {default:8.3f} {python:9.3f} {default / python:8.3f} "
              f"{default / ideal:6.2f}")
    for name, path, _, _, reasons in rows:
        if path == "python":
            print(f"  {name}: {'; '.join(reasons)}")
    if args.monte_carlo:
        fast = _monte_carlo(args.monte_carlo, None)
        slow = _monte_carlo(args.monte_carlo, LoopPath.PYTHON)
        print(f"exp1_hardware Monte Carlo, {args.monte_carlo} seeds, one process: {fast:.1f} cases/min "
              f"(default loop) vs {slow:.1f} (Python path): {fast / slow:.2f}x")


if __name__ == "__main__":
    main()
