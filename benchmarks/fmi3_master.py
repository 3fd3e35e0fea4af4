"""Loop wall time of Experiment 1 on FMI 2.0 FMUs against their FMI 3.0 twins.

Run ``python benchmarks/fmi3_master.py`` (under a minute on 2 cores; ``--repeats 5`` for the
best of five).  The FMI 3.0 FMUs compile the same C core as the FMI 2.0 ones; niswarm's master
calls them through ``orchestrator/master/_fmi3.py``, whose per-step calls are FMI 2.0 shaped
C shims (one extra indirect call per FMI call).  Printed per loop path (the default C block
loop and the Python reference loop): the best loop wall time of each version
(``run.json["loop_wall_time_s"]``, instantiation excluded), the ratio FMI 3 / FMI 2, and
whether the two runs' arrays are identical.  The machine's load average is printed first.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np

from niswarm.fmus import build_fmu
from niswarm.orchestrator import LoopPath, ScenarioFmus, loads_scenario, run_scenario, scenario_requests

ROOT = Path(__file__).resolve().parents[1]


def _fmus(scenario: object, out: Path, fmi: int) -> ScenarioFmus:
    reqs = scenario_requests(scenario)
    built = [build_fmu(r.model, out / f"fmi{fmi}", integration_step=r.integration_step, fmi=fmi) for r in reqs]
    return ScenarioFmus(controller=next(b for r, b in zip(reqs, built) if r.plant is None),
                        plants={r.plant: b for r, b in zip(reqs, built) if r.plant is not None})


def _best(scenario: object, fmus: ScenarioFmus, loop: LoopPath | None, repeats: int) -> tuple[float, dict]:
    best, arrays = float("inf"), {}
    for _ in range(repeats):
        r = run_scenario(scenario, fmus=fmus, loop=loop)
        if not r.completed:
            raise SystemExit(str(r.status))
        best = min(best, r.run_info["loop_wall_time_s"])
        arrays = {"y": np.asarray(r.recording.y), "u": np.asarray(r.recording.u)}
    return best, arrays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds of Exp 1")
    args = parser.parse_args()
    print(f"cpus {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    text = (ROOT / "scenarios" / "exp1.toml").read_text().replace("duration = 40.0", f"duration = {args.duration}")
    scenario = loads_scenario(text).scenario
    with tempfile.TemporaryDirectory(prefix="niswarm-fmi3-bench-") as tmp:
        sets = {fmi: _fmus(scenario, Path(tmp), fmi) for fmi in (2, 3)}
        print(f"Exp 1, 4 agents, {args.duration:g} s, best of {args.repeats}")
        print(f"{'loop':<8} {'FMI 2 s':>9} {'FMI 3 s':>9} {'3 / 2':>7}  identical")
        for loop in (None, LoopPath.PYTHON):
            (t2, a2), (t3, a3) = (_best(scenario, sets[fmi], loop, args.repeats) for fmi in (2, 3))
            same = all(np.array_equal(a2[k], a3[k]) for k in a2)
            print(f"{(loop or LoopPath.C_BLOCK).value:<8} {t2:9.3f} {t3:9.3f} {t3 / t2:7.2f}  {same}")


if __name__ == "__main__":
    main()
