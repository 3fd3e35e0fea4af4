"""Sweep scaling benchmark: 16 quadcopter cases of Exp 1 on 1 and 2 Dask workers.

Run ``python benchmarks/sweep_scaling.py`` (16 cases of the full 40 s Exp 1, a few
minutes on 2 cores) or ``--quick`` (4 cases, 2 s simulated).

The cases: ``scenarios/exp1.toml`` with quadcopters, 5 cm position noise, ``repeats``
copies with derived seeds (a Monte Carlo over noise seeds), CSV output off.

What is measured, all in this invocation:

* ``plain``: the baseline — every case's scenario run in this process, one after the
  other, by ``run_scenario`` with the same prebuilt FMUs (what ``niswarm run`` costs per
  case once its FMUs exist): seconds per case.
* ``sweep W``: ``run_sweep`` on a fresh LocalCluster of W worker processes, FMUs already
  built (their folder copied in, so nothing compiles).  ``span`` = submitting the cases
  to the last outcome; ``startup`` = call to cluster ready (validation, FMU reuse check,
  cluster start); ``first`` = call to the first finished case.
* ``worker CPU``: process CPU time of a case on its worker (``case_cpu_s``), against the
  plain run's CPU time: the overhead free of the machine's load.
* ``speed-up`` = span(1 worker) / span(2 workers) (goal >= 1.8 on 2 cores);
  ``overhead`` = span(1 worker) / (cases x plain per case) - 1 (goal <= 10 %).

The machine may be shared: the load average is printed first; compare only the ratios.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _sweep_text(cases: int, duration: float) -> str:
    return f"""
name = "sweep_scaling"
seed = 1
scenario = "{ROOT / 'scenarios' / 'exp1.toml'}"
repeats = {cases}
seeds = "derived"
[overrides]
"plant.model" = "quadcopter"
"measurement.position_noise_std" = 0.05
"simulation.duration" = {duration}
"outputs.csv" = false
"""


def _context() -> str:
    load = os.getloadavg()
    return (f"CPUs usable: {len(os.sched_getaffinity(0))}; load average {load[0]:.1f} "
            f"{load[1]:.1f} {load[2]:.1f} (shared machine: compare ratios only)")


def _plain(loaded, store_dir: Path) -> tuple[float, float, int]:  # noqa: ANN001
    """Wall and CPU seconds per case of run_scenario with the prebuilt FMUs, in process."""
    from niswarm.fmus import BuiltFmu
    from niswarm.orchestrator import ScenarioFmus, loads_scenario, run_scenario, scenario_requests
    from niswarm.orchestrator.sweep import expand_cases, request_key

    cases = expand_cases(loaded)
    base = loaded.base_source
    total = cpu = 0.0
    for case in cases:
        sc = loads_scenario(case.scenario, base_dir=base.parent, file=base.name)
        controller, plants = None, {}
        for request in scenario_requests(sc.scenario):
            path = next((store_dir / request_key(request)[:16]).glob("*.fmu"))
            built = BuiltFmu(path, "", request.model.name)
            if request.plant is None:
                controller = built
            else:
                plants[request.plant] = built
        t0, c0 = time.perf_counter(), time.process_time()
        result = run_scenario(sc, fmus=ScenarioFmus(controller, plants))
        total += time.perf_counter() - t0
        cpu += time.process_time() - c0
        if not result.completed:
            raise SystemExit(f"plain run of case {case.index} failed: {result.status}")
    return total / len(cases), cpu / len(cases), len(cases)


def main(argv: list[str] | None = None) -> int:
    from niswarm.orchestrator.sweep import loads_sweep, run_sweep

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 cases, 2 s simulated")
    parser.add_argument("--cases", type=int, default=None)
    parser.add_argument("--duration", type=float, default=None, help="simulated s per case")
    args = parser.parse_args(argv)
    cases = args.cases or (4 if args.quick else 16)
    duration = args.duration or (2.0 if args.quick else 40.0)
    print(_context())
    with tempfile.TemporaryDirectory(prefix="niswarm-sweep-bench-") as tmp:
        tmp_path = Path(tmp)
        file = tmp_path / "bench.toml"
        file.write_text(_sweep_text(cases, duration))
        loaded = loads_sweep(file.read_text(), file=file)
        warm = run_sweep(loads_sweep(_sweep_text(1, 0.1), file=file), tmp_path / "warm", workers=1)
        fmus = tmp_path / "warm" / "fmus"
        per_case, per_case_cpu, n = _plain(loaded, fmus)
        print(f"{n} cases of Exp 1 (quadcopters, {duration:g} s simulated, 5 cm noise); "
              f"FMUs built once ({len(warm.fmus)} files) before timing")
        print(f"plain run_scenario, in process: {per_case:.3f} s per case "
              f"({n * per_case:.2f} s for {n}); CPU {per_case_cpu:.3f} s per case")
        spans, cpus = {}, {}
        for workers in (1, 2):
            out = tmp_path / f"w{workers}"
            shutil.copytree(fmus, out / "fmus")
            r = run_sweep(loaded, out, workers=workers)
            if not r.complete:
                raise SystemExit(f"sweep on {workers} worker(s) incomplete: {r.counts}")
            spans[workers] = r.span_s
            cpu = sum(row["case_cpu_s"] for row in r.rows) / n
            cpus[workers] = cpu
            print(f"sweep, {workers} worker(s): span {r.span_s:.2f} s ({r.span_s / n:.3f} s per "
                  f"case), startup {r.startup_s:.2f} s, first result after "
                  f"{r.time_to_first_s:.2f} s, total {r.wall_time_s:.2f} s; worker CPU "
                  f"{cpu:.3f} s per case")
        print(f"speed-up 2 vs 1 worker: {spans[1] / spans[2]:.2f}x (goal >= 1.8x on 2 cores)")
        print(f"per-case overhead of the sweep (1 worker) vs plain: "
              f"{100.0 * (spans[1] / (n * per_case) - 1.0):+.1f} % wall (goal <= 10 %), "
              f"{100.0 * (cpus[1] / per_case_cpu - 1.0):+.1f} % CPU per case on the worker")
    return 0


if __name__ == "__main__":
    sys.exit(main())
