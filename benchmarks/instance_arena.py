"""The instance arena (``orchestrator/master/_arena.py``) against calloc, in one invocation.

1. The master itself: the ``cosim_scaling.py`` ring of N quadcopters on one thread, with the
   arena (the default), the arena on 4 KiB pages, and without it
   (``BatchLibrary.instance_arena`` returning None: every instance from libc's calloc,
   between the master's own Python and numpy allocations), interleaved rounds; CPU time of the
   step loop per agent-step (an observer
   takes ``time.process_time`` at the loop's start and end), the minimum and the median.
   Results compared bit for bit.
2. The callgrind counts of the bare doStep driver (``_instruction_counts.py``) with calloc
   (consecutive callocs: the best case for calloc, nothing between the instances) and
   with the arena: instructions, D1 and LL (1 MiB L2) misses per agent-step.

    python benchmarks/instance_arena.py [--sizes 1024 4096] [--rounds 5] [--no-counts]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from niswarm.fmus import fmi_header_dir
from niswarm.models import PlantKind
from niswarm.orchestrator import run_scenario
from niswarm.orchestrator.master.native import BatchLibrary

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _instruction_counts import callgrind_available, count_size  # noqa: E402 - the benchmarks folder is no package
from cosim_scaling import build_benchmark_fmus, scaling_scenario  # noqa: E402

_WITH = BatchLibrary.instance_arena


class _LoopCpu:
    """CPU seconds between the loop's start and end."""

    def on_start(self, event) -> None:
        self.t0 = time.process_time()

    def on_step(self, event) -> None:
        pass

    def on_block(self, event) -> None:
        pass

    def on_end(self, status) -> None:
        self.cpu = time.process_time() - self.t0


def _small_pages(self):
    return _WITH(self, huge=False)  # contiguity without the TLB reach


_VARIANTS = {"calloc": lambda self: None, "arena": _WITH, "arena, 4 KiB pages": _small_pages}


def _run(scenario, fmus, variant: str) -> tuple[float, np.ndarray]:
    BatchLibrary.instance_arena = _VARIANTS[variant]
    probe = _LoopCpu()
    result = run_scenario(scenario, fmus=fmus, threads=1, observers=[probe])
    assert result.completed, result.status
    return probe.cpu, np.asarray(result.recording.y)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 4096])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=0.5)
    ap.add_argument("--no-counts", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="niswarm-arena-") as tmp:
        fmus = build_benchmark_fmus(Path(tmp) / "fmus")
        print("| N | allocation | µs/agent-step CPU (min / median) | / calloc (min) | identical |")
        print("|---|---|---|---|---|")
        for n in args.sizes:
            scenario = scaling_scenario(n, duration=args.duration, rng=np.random.default_rng(1))
            per = n * round(args.duration / 0.01) / 1e6
            cpu: dict[str, list[float]] = {v: [] for v in _VARIANTS}
            ys = {}
            for _ in range(args.rounds):
                for variant in _VARIANTS:
                    t, ys[variant] = _run(scenario, fmus, variant)
                    cpu[variant].append(t / per)
            for variant, times in cpu.items():
                print(f"| {n} | {variant} | {min(times):.3f} / {statistics.median(times):.3f} | "
                      f"{min(times) / min(cpu['calloc']):.3f} | "
                      f"{np.array_equal(ys['calloc'], ys[variant])} |", flush=True)
        BatchLibrary.instance_arena = _WITH
        if args.no_counts or not callgrind_available():
            return
        print("\n| N | allocation | instructions/agent-step | D1 misses | LL (1 MiB) misses |")
        print("|---|---|---|---|---|")
        for n in args.sizes:
            for arena in (False, True):
                c = count_size(n, plant_fmu=fmus.plants[PlantKind.QUADCOPTER].path,
                               controller_fmu=fmus.controller.path, include=fmi_header_dir(),
                               arena=arena)
                print(f"| {n} | {'arena' if arena else 'calloc'} | {c.instructions:,.0f} | "
                      f"{c.d1_misses:.2f} | {c.ll_misses:.2f} |", flush=True)


if __name__ == "__main__":
    main()
