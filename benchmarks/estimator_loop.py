"""Loop wall time of Exp 1 (quadcopters) with the on-board estimator, per step path.

Runs, in one invocation, Exp 1 with quadcopter plants and LPS noise (0.1 m): without an
estimator on the C loop (the baseline), and with ``[estimator] kind = "imu-kalman"`` (an
``imu_kalman`` FMU per agent, stepped by the master; the hand-over a C kernel) on the
Python reference path, on the C loop, and on the C loop with two threads.  Prints the
minimum loop wall time of ``--repeats`` runs (``run.json["loop_wall_time_s"]``: the
stepping loop only) and its ratio to the baseline.  Usage:

    python benchmarks/estimator_loop.py [--duration 40] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import tomllib
from pathlib import Path

from niswarm.orchestrator import LoadedScenario, LoopPath, loads_scenario, run_scenario

_EXP1 = Path(__file__).resolve().parents[1] / "scenarios" / "exp1.toml"


def _scenario(duration: float, *, estimator: bool) -> LoadedScenario:
    data = tomllib.loads(_EXP1.read_text())
    data["simulation"]["duration"] = duration
    data["plant"] = {"model": "quadcopter"}
    data["measurement"] = {"position_noise_std": 0.1}
    if estimator:
        data["estimator"] = {"kind": "imu-kalman"}
    return loads_scenario(data)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=40.0, help="simulated seconds")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"CPUs {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; Exp 1, 4 quadcopters, "
          f"{args.duration:g} s simulated, min of {args.repeats} runs")
    plain, onboard = (_scenario(args.duration, estimator=e) for e in (False, True))
    cases = (("noise, no estimator (baseline)", plain, {}),
             ("noise + estimator, python path", onboard, {"loop": LoopPath.PYTHON}),
             ("noise + estimator, C loop", onboard, {}),
             ("noise + estimator, C loop, 2 threads", onboard, {"threads": 2}))
    base = None
    for label, sc, options in cases:
        runs = [run_scenario(sc, **options) for _ in range(args.repeats)]
        wall = min(r.run_info["loop_wall_time_s"] for r in runs)
        base = wall if base is None else base
        print(f"{label:40s} {runs[0].run_info['loop_path']:12s} loop {wall:7.3f} s  "
              f"x{wall / base:5.2f} of the baseline")


if __name__ == "__main__":
    main()
