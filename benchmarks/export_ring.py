"""The exported swarm in libcosim against niswarm: wall time and agreement, ring of N agents.

Run ``python benchmarks/export_ring.py`` (N = 16, 64; 2 s simulated; quadcopters), or
``--sizes 64 --duration 5 --plant double-integrator --repeats 3``.

System per N: one group on an undirected ring (weights 1), one static target pinned to
agent 1, a circle formation of radius N*0.3/(2*pi) m, the Exp 1 NI controller, the
communication step 0.01 s and RK4 step 0.001 s; agents start 5 cm off their slots.
It is exported with ``niswarm export`` (OSP structure: N plants, N controllers and the
base-station FMU, 9 N connections) and run

* by libcosim (libcosimpy, ``from_osp_config_file``; in a subprocess since it can
  segfault; pinned to one CPU like niswarm's single-threaded loop, unless
  ``--libcosim-all-cpus``): ``lc wall`` = ``simulate_until`` wall time;
* by niswarm, Jacobi (the same schedule: its results must agree to round-off) and
  sequential: ``ns wall`` = the execution's wall time (``RunResult.wall_time_s``,
  recorder included; FMU build excluded).

``lc/ns`` = lc wall / niswarm Jacobi wall (> 1: niswarm faster); ``|lc - ns|`` = max
position difference between libcosim and niswarm Jacobi [m].  Each figure is the minimum
over ``--repeats`` runs; all are measured in the same invocation (the machine may be
shared and loaded: compare the ratios, not the absolute times).
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from niswarm.orchestrator import AlgorithmKind, PlantKind, loads_scenario, run_scenario
from niswarm.orchestrator.export import ExportFormat, export_scenario

__all__ = ["main", "ring_scenario"]

COMM_STEP = 0.01


def ring_scenario(n: int, *, duration: float, plant: PlantKind) -> dict:
    """N agents on a ring, one static target pinned to agent 1 (a scenario dict)."""
    radius = n * 0.3 / (2 * math.pi)
    phases = [2 * math.pi * i / n for i in range(n)]
    return {
        "name": f"ring{n}", "seed": 0,
        "simulation": {"duration": duration, "communication_step": COMM_STEP,
                       "integration_step": 0.001},
        "controller": {"sigma": 20.0, "transfer_function": {"num": [-1.0, -1.0], "den": [1.0, 10.0]}},
        "plant": {"model": plant.value},
        "agents": [{"name": f"cf{i + 1}", "position": [radius * math.cos(p) + 0.05,
                                                       radius * math.sin(p), 1.0]}
                   for i, p in enumerate(phases)],
        "groups": [{"name": "R", "agents": [f"cf{i + 1}" for i in range(n)],
                    "formation": {"kind": "circle", "radius": radius, "angular_rate": 0.0,
                                  "phases": phases, "z": 0.0}}],
        "targets": [{"name": "T1", "trajectory": {"kind": "static", "position": [0.0, 0.0, 1.0]}}],
        "graph": {"edges": [{"between": [f"cf{i + 1}", f"cf{(i + 1) % n + 1}"]} for i in range(n)],
                  "pins": [{"target": "T1", "agent": "cf1"}]},
    }


def _child(osp_dir: str, n_agents: str, n_steps: str, out: str) -> None:
    """libcosim in this (child) process: simulate, record the positions, time it."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    n = int(n_steps)
    ex = CosimExecution.from_osp_config_file(osp_dir)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    obs = CosimObserver.create_time_series(buffer_size=n + 10)
    ex.add_observer(obs)
    refs = []
    for i in range(int(n_agents)):
        slave = index[f"cf{i + 1}_plant"]
        vr = {v.name.decode(): v.reference for v in ex.slave_variables(slave)}
        for ax in "xyz":
            refs.append((slave, vr[f"pos.{ax}"]))
            obs.start_time_series(slave, vr[f"pos.{ax}"], CosimVariableType.REAL)
    h_ns = round(COMM_STEP * 1e9)
    t0 = time.perf_counter()
    ex.simulate_until(target_time=(n + 1) * h_ns)  # the observer lags one step (libcosimpy 0.0.6)
    wall = time.perf_counter() - t0
    y = np.array([obs.time_series_real_samples(s, r, 0, n + 2)[2] for s, r in refs]).T
    np.savez(out, y=y.reshape(n + 1, -1, 3), wall=wall)


def _libcosim(osp_dir: Path, n_agents: int, n_steps: int, tmp: Path, *,
              one_cpu: bool) -> tuple[float, np.ndarray]:
    out = tmp / "lc.npz"
    cmd = [sys.executable, __file__, "--child", str(osp_dir), str(n_agents), str(n_steps), str(out)]
    kwargs = {}
    if one_cpu and hasattr(os, "sched_setaffinity"):
        cpu = min(os.sched_getaffinity(0))
        kwargs["preexec_fn"] = lambda: os.sched_setaffinity(0, {cpu})
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, **kwargs)
    if proc.returncode != 0:
        raise RuntimeError(f"libcosim failed ({proc.returncode}): {proc.stderr[-2000:]}")
    data = np.load(out)
    return float(data["wall"]), data["y"]


def measure(n: int, *, duration: float, plant: PlantKind, repeats: int,
            one_cpu: bool) -> dict[str, float]:
    """Figures of one ring size (minimum wall times over ``repeats``)."""
    loaded = loads_scenario(ring_scenario(n, duration=duration, plant=plant))
    n_steps = round(duration / COMM_STEP)
    with tempfile.TemporaryDirectory(prefix="niswarm-export-bench-") as tmp:
        t0 = time.perf_counter()
        result = export_scenario(loaded, out_dir=Path(tmp) / "x", formats=(ExportFormat.OSP,))
        export_s = time.perf_counter() - t0
        lc, ns_j, ns_s, diff = math.inf, math.inf, math.inf, 0.0
        for _ in range(repeats):
            wall, y_lc = _libcosim(result.osp.parent, n, n_steps, Path(tmp), one_cpu=one_cpu)
            jac = run_scenario(loaded, algorithm=AlgorithmKind.JACOBI)
            seq = run_scenario(loaded, algorithm=AlgorithmKind.SEQUENTIAL)
            lc, ns_j, ns_s = min(lc, wall), min(ns_j, jac.wall_time_s), min(ns_s, seq.wall_time_s)
            diff = max(diff, float(np.abs(y_lc - jac.recording.y).max()))
    return {"N": n, "steps": n_steps, "export_s": export_s, "lc_s": lc, "ns_jacobi_s": ns_j,
            "ns_sequential_s": ns_s, "lc_over_ns": lc / ns_j, "max_diff_m": diff}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[16, 64])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds")
    parser.add_argument("--plant", type=PlantKind, default=PlantKind.QUADCOPTER,
                        choices=list(PlantKind))
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--libcosim-all-cpus", action="store_true",
                        help="let libcosim's worker threads use every CPU")
    args = parser.parse_args(argv)
    print(f"# CPUs {os.cpu_count()}, load average {os.getloadavg()[0]:.2f}; plant {args.plant.value}, "
          f"{args.duration:g} s simulated, h = {COMM_STEP} s, min of {args.repeats}")
    print(f"{'N':>5} {'steps':>6} {'export s':>9} {'lc wall s':>10} {'ns jacobi s':>12} "
          f"{'ns seq s':>9} {'lc/ns':>6} {'|lc - ns| m':>12}")
    for n in args.sizes:
        f = measure(n, duration=args.duration, plant=args.plant, repeats=args.repeats,
                    one_cpu=not args.libcosim_all_cpus)
        print(f"{f['N']:>5} {f['steps']:>6} {f['export_s']:>9.2f} {f['lc_s']:>10.3f} "
              f"{f['ns_jacobi_s']:>12.3f} {f['ns_sequential_s']:>9.3f} {f['lc_over_ns']:>6.2f} "
              f"{f['max_diff_m']:>12.2e}")
    return 0


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        _child(*sys.argv[2:6])
        sys.exit(0)
    sys.exit(main())
