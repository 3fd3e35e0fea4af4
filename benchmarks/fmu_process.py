"""Cost of running an FMU out of process (``fmu.process = "out"``) against in process.

Two measurements, both against an in-process baseline measured in the same invocation:

* per call: one double-integrator instance driven by the adapter directly, a loop of
  ``set a_cmd`` / ``doStep`` / ``get pos`` (3 FMI calls), in process (:class:`Slave`) and
  through a worker process (:class:`ProxySlave`) [µs per call, ratio];
* per run: Exp 1 (4 agents, double-integrator plants) with our plant FMU named as a
  third-party FMU, ``process = "in"`` (batched C loop) and ``"out"`` (one worker, Python
  reference path) [loop wall s, real-time factor, ratio].  The first out-of-process run
  of a process also starts the worker launcher (once per process): reported apart.

Usage::

    python benchmarks/fmu_process.py [--calls N] [--duration S] [--quick]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from niswarm.fmus import build_all, plant_request
from niswarm.models import PlantKind
from niswarm.orchestrator import load_scenario, run_scenario
from niswarm.orchestrator.master import FmuUnit, FmuWorker, ProxySlave, Slave

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True, slots=True)
class CallFigures:
    in_us: float    # µs per FMI call, in process
    out_us: float   # µs per FMI call, through the worker
    calls: int
    first_worker_s: float  # the first worker of the process: launcher start-up + fork + open

    @property
    def ratio(self) -> float:
        return self.out_us / self.in_us


@dataclass(frozen=True, slots=True)
class RunFigures:
    in_loop_s: float   # the stepping loop (on_start .. on_end), plant in process
    out_loop_s: float  # the same, plant out of process
    out_setup_s: float  # instantiation and initialisation out of process (worker start)
    simulated_s: float

    @property
    def ratio(self) -> float:
        return self.out_loop_s / self.in_loop_s


class _Driver:
    """(set a_cmd, doStep, get pos) loops on one initialised slave; the step counter k
    carries on across loops (t_k = k h: an FMU refuses to step back in time)."""

    def __init__(self, slave: Slave | ProxySlave) -> None:
        self.slave, self.k = slave, 0
        self.inp = slave.block(["a_cmd.x", "a_cmd.y", "a_cmd.z"])
        self.out = slave.block(["pos.x", "pos.y", "pos.z"])
        self.inp.values[:] = (0.1, -0.2, 0.05)

    def __call__(self, iterations: int) -> float:
        """Seconds for ``iterations`` loops."""
        slave, inp, out, k0 = self.slave, self.inp, self.out, self.k
        t0 = time.perf_counter()
        for k in range(k0, k0 + iterations):
            slave.set_block(inp)
            slave.do_step(k * 0.01, 0.01)
            slave.get_block(out)
        self.k = k0 + iterations
        return time.perf_counter() - t0


def _start(slave: Slave | ProxySlave) -> None:
    slave.instantiate()
    slave.setup(start_time=0.0)
    slave.enter_initialization()
    slave.exit_initialization()


def measure_calls(plant_fmu: Path, workdir: Path, *, iterations: int) -> CallFigures:
    """Per-call cost in and out of process (the same FMU, the same calls)."""
    unit = FmuUnit.open(plant_fmu, workdir=workdir)
    local = Slave(unit, instance_name="bench.in")
    _start(local)
    t0 = time.perf_counter()
    worker = FmuWorker(plant_fmu, workdir=workdir, call_timeout=60.0)
    remote = ProxySlave(worker, unit, instance_name="bench.out")
    first_worker = time.perf_counter() - t0
    _start(remote)
    drive_in, drive_out = _Driver(local), _Driver(remote)
    drive_in(50), drive_out(50)  # warm-up
    t_in = min(drive_in(iterations) for _ in range(3))
    t_out = min(drive_out(iterations) for _ in range(3))
    for slave in (local, remote):
        slave.terminate()
        slave.free()
    calls = 3 * iterations
    return CallFigures(1e6 * t_in / calls, 1e6 * t_out / calls, calls, first_worker)


def _scenario(tmp: Path, plant_fmu: Path, process: str, duration: float) -> Path:
    text = (ROOT / "scenarios" / "exp1.toml").read_text()
    text = text.replace("duration = 40.0", f"duration = {duration!r}")
    text = text.replace("t_start = 25.0", f"t_start = {duration / 2!r}")
    text += f'\n[plant.fmu]\npath = "{plant_fmu}"\nprocess = "{process}"\n'
    path = tmp / f"exp1-{process}.toml"
    path.write_text(text)
    return path


class _LoopClock:
    """An observer timing the stepping loop: from ``on_start`` (every slave initialised)
    to ``on_end``."""

    def __init__(self) -> None:
        self.start = self.end = 0.0

    def on_start(self, event: object) -> None:
        self.start = time.perf_counter()

    def on_step(self, event: object) -> None: ...

    def on_end(self, status: object) -> None:
        self.end = time.perf_counter()


def measure_runs(plant_fmu: Path, tmp: Path, *, duration: float) -> RunFigures:
    """Exp 1 with the plant FMU in and out of process (the stepping loop; best of 2)."""
    def run(process: str) -> tuple[float, float]:
        clock = _LoopClock()
        result = run_scenario(load_scenario(_scenario(tmp, plant_fmu, process, duration)),
                              observers=[clock])
        if not result.completed:
            raise RuntimeError(f"benchmark run {process}: {result.status}")
        loop = clock.end - clock.start
        return loop, result.wall_time_s - loop

    outs = [run("out") for _ in range(2)]
    ins = [run("in") for _ in range(2)]
    return RunFigures(min(x[0] for x in ins), min(x[0] for x in outs),
                      min(x[1] for x in outs), duration)


def _machine() -> str:
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return f"CPUs {os.cpu_count()}, load average {load} (timings on a loaded machine are noisy)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=3000, help="loop iterations (3 calls each)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated s per run")
    parser.add_argument("--quick", action="store_true", help="300 iterations, 1 s runs")
    args = parser.parse_args()
    iterations, duration = (300, 1.0) if args.quick else (args.calls, args.duration)
    print(_machine())
    with tempfile.TemporaryDirectory(prefix="niswarm-bench-") as tmp:
        plant = build_all([plant_request(PlantKind.DOUBLE_INTEGRATOR)], Path(tmp) / "fmus")[0].path
        work = Path(tmp) / "work"
        work.mkdir()
        c = measure_calls(plant, work, iterations=iterations)
        print(f"first worker of the process (launcher start-up, fork, open FMU): "
              f"{c.first_worker_s:.2f} s")
        print(f"per call ({c.calls} calls: set a_cmd, doStep, get pos): in process "
              f"{c.in_us:.2f} µs, out of process {c.out_us:.2f} µs, ratio {c.ratio:.1f}x, "
              f"+{c.out_us - c.in_us:.1f} µs per call")
        r = measure_runs(plant, Path(tmp), duration=duration)
        print(f"Exp 1, 4 agents, {r.simulated_s:g} s simulated, stepping loop: plant in process "
              f"{r.in_loop_s:.3f} s (RTF {r.simulated_s / r.in_loop_s:.0f}x), out of process "
              f"{r.out_loop_s:.3f} s (RTF {r.simulated_s / r.out_loop_s:.0f}x), ratio "
              f"{r.ratio:.1f}x; out-of-process set-up (worker start, init) {r.out_setup_s:.3f} s")


if __name__ == "__main__":
    main()
