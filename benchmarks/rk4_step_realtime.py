"""N quadcopters (the ``cosim_scaling.py`` ring) on 1 and 2 threads at two RK4 steps: the
default 1 ms and a coarser one whose error at the communication points the accuracy table
(``rk4_step_accuracy.py``) puts below 1 mm.  Prints the loop's real-time factor
(``run.json["real_time_factor"]``: simulated time / wall time of the step loop) and µs per
agent-step for each, the rounds interleaved and the best kept (the machine is shared).

    python benchmarks/rk4_step_realtime.py [--sizes 1024 4096] [--steps 0.001 0.01]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from niswarm.orchestrator import build_scenario_fmus, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cosim_scaling  # noqa: E402 - the benchmarks folder is no package


def _scenario(n: int, step: float, duration: float):
    cosim_scaling.INTEGRATION_STEP = step  # read by the scenario builder
    return cosim_scaling.scaling_scenario(n, duration=duration, rng=np.random.default_rng(1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.001, 0.01])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="niswarm-rt-") as tmp:
        fmus = {h: build_scenario_fmus(_scenario(4, h, 0.01), Path(tmp) / f"h{h}") for h in args.steps}
        print("| N | RK4 step [s] | threads | real-time factor | µs per agent-step (wall) |")
        print("|---|---|---|---|---|")
        for n in args.sizes:
            best: dict[tuple[float, int], float] = {}
            for _ in range(args.rounds):
                for h in args.steps:
                    scenario = _scenario(n, h, args.duration)
                    for t in args.threads:
                        info = run_scenario(scenario, fmus=fmus[h], threads=t).run_info
                        key = (h, t)
                        best[key] = max(best.get(key, 0.0), info["real_time_factor"])
            for (h, t), rtf in sorted(best.items()):
                us = cosim_scaling.COMM_STEP / rtf / n * 1e6
                print(f"| {n} | {h:g} | {t} | {rtf:.2f} | {us:.2f} |", flush=True)


if __name__ == "__main__":
    main()
