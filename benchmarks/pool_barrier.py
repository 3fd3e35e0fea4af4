"""The thread pool's barriers against its slices' work: one barrier per point (this tree)
against two (the C loop of an older commit), in one invocation.

Both step-loop libraries are compiled here from their sources (this tree's
``orchestrator/master/c`` and ``git show REV:orchestrator/master/c/*`` plus this tree's
instance arena; the loop's struct is the same in both, only the pool differs) and swapped under the same run: the
``cosim_scaling.py`` ring of N quadcopters on 2 threads (and 1 thread: the slice work
without a barrier), interleaved rounds, the minimum loop time (``loop_wall_time_s``).
Printed per N: µs per point for each, their difference (≈ one barrier round, what the
second barrier cost) and the one-thread loop's µs per point / 2 (a slice's work).  The two
libraries' results are compared bit for bit.

    python benchmarks/pool_barrier.py [--sizes 16 64 256 1024] [--rev 9d10fcc] [--rounds 5]
"""

from __future__ import annotations

import argparse
import ctypes
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from niswarm.orchestrator import run_scenario
from niswarm.orchestrator.master.native import BatchLibrary

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cosim_scaling import build_benchmark_fmus, scaling_scenario  # noqa: E402 - the benchmarks folder is no package

ROOT = Path(__file__).resolve().parents[1]
C_DIR = "orchestrator/master/c"


def _old_sources(rev: str, into: Path) -> Path:
    names = subprocess.run(["git", "-C", str(ROOT), "ls-tree", "--name-only", f"{rev}:{C_DIR}"],
                           capture_output=True, text=True, check=True).stdout.split()
    into.mkdir(parents=True)
    for name in names:
        blob = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{C_DIR}/{name}"],
                              capture_output=True, check=True).stdout
        (into / name).write_bytes(blob)
    for own in ("niswarm_arena.c",):  # what the master of this tree needs beside the loop
        if not (into / own).exists():
            (into / own).write_bytes((ROOT / C_DIR / own).read_bytes())
    return into


CFLAGS = ("-shared", "-fPIC", "-O2", "-ffp-contract=off", "-pthread")  # the master's build


def _compiled(src: Path, out: Path) -> BatchLibrary:
    sources = sorted(str(p) for p in src.iterdir() if p.suffix == ".c")
    subprocess.run(["gcc", *CFLAGS, f"-I{src}", *sources, "-o", str(out), "-lm"], check=True)
    return BatchLibrary.from_library(ctypes.CDLL(str(out)))


def _use(lib: BatchLibrary) -> None:
    """Make every BatchLibrary.load() of this process return ``lib``."""
    BatchLibrary.load = classmethod(lambda cls: lib)


def _run(n: int, threads: int, fmus, duration: float):
    scenario = scaling_scenario(n, duration=duration, rng=np.random.default_rng(1))
    result = run_scenario(scenario, fmus=fmus, threads=threads)
    assert result.completed, result.status
    info = result.run_info
    return info["loop_wall_time_s"] / info["n_steps"] * 1e6, np.asarray(result.recording.y)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--rev", default="9d10fcc", help="the commit with two barriers per point")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=1.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="niswarm-pool-") as tmp:
        work = Path(tmp)
        libs = {"two barriers": _compiled(_old_sources(args.rev, work / "old"), work / "old.so"),
                "one barrier": _compiled(ROOT / C_DIR, work / "new.so")}
        fmus = build_benchmark_fmus(work / "fmus")
        print("| N | µs/point, 2 barriers | µs/point, 1 barrier | difference | "
              "1 thread µs/point / 2 (a slice's work) | identical |")
        print("|---|---|---|---|---|---|")
        for n in args.sizes:
            best: dict[str, float] = {}
            ys: dict[str, np.ndarray] = {}
            one = float("inf")
            for _ in range(args.rounds):
                for name, lib in libs.items():
                    _use(lib)
                    us, ys[name] = _run(n, 2, fmus, args.duration)
                    best[name] = min(best.get(name, float("inf")), us)
                _use(libs["one barrier"])
                one = min(one, _run(n, 1, fmus, args.duration)[0])
            same = np.array_equal(ys["two barriers"], ys["one barrier"])
            a, b = best["two barriers"], best["one barrier"]
            print(f"| {n} | {a:.1f} | {b:.1f} | {a - b:+.1f} | {one / 2:.1f} | {same} |", flush=True)


if __name__ == "__main__":
    main()
