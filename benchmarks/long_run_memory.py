"""Peak memory of a long Exp 1 run (issue 22 item 4): the recording streamed to disk.

Run ``python benchmarks/long_run_memory.py [--durations 1000 10000 100000]
[--baseline-python /path/to/old/venv/bin/python] [--post]``.

Each run is Exp 1 (``scenarios/exp1.toml``, 4 quadcopter FMUs, h = 0.01 s) with the
duration changed, ``run_scenario(..., out_dir=DIR)`` in a fresh process, as the ``niswarm
run`` command does; the process prints its own peak resident set size (``ru_maxrss``:
heap, the FMUs' libraries and any file pages it maps) and wall time.  With
``--baseline-python`` the same runs are made by another installation too (e.g. ``git
main``'s code, which keeps the whole recording in memory until the end); a baseline
duration whose estimated peak exceeds ``--baseline-max-gb`` is skipped (17 GB at
100,000 s on main).  The run folder is deleted after each run; its size is printed.

With ``--post`` each run is ``niswarm run SCENARIO --out DIR --replay viser,meshcat --plots
--report`` instead (the command's ``main`` in the fresh process): the peak is the larger of
the process's own and its output workers' (forked children, ``RUSAGE_CHILDREN``), the wall
time covers the run and its outputs, and the row gives the replay pages', the report's and
the plots' sizes.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_CHILD = r"""
import json, resource, sys, time
from pathlib import Path
t0 = time.perf_counter()
from niswarm.orchestrator import run_scenario
result = run_scenario(Path(sys.argv[1]), out_dir=Path(sys.argv[2]))
wall = time.perf_counter() - t0
files = {p.name: p.stat().st_size for p in Path(sys.argv[2]).iterdir() if p.is_file()}
print(json.dumps({"status": str(result.status), "wall_s": wall,
                  "loop_s": result.run_info["loop_wall_time_s"],
                  "write_s": result.stage_times_s.get("write", float("nan")),
                  "samples": int(result.recording.t.size),
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "files": files}))
"""

_POST_CHILD = r"""
import contextlib, io, json, resource, sys, time
from pathlib import Path
t0 = time.perf_counter()
from niswarm.orchestrator.cli import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(["run", sys.argv[1], "--out", sys.argv[2], "--replay", "viser,meshcat", "--plots", "--report"])
wall = time.perf_counter() - t0
out = Path(sys.argv[2])
files = {p.relative_to(out).as_posix(): p.stat().st_size for p in out.rglob("*") if p.is_file()}
peak = max(resource.getrusage(who).ru_maxrss for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
print(json.dumps({"status": f"exit {code}", "wall_s": wall, "peak_rss_mb": peak / 1024, "files": files}))
"""


def _scenario(folder: Path, duration: float) -> Path:
    text = (ROOT / "scenarios" / "exp1.toml").read_text()
    text = text.replace("duration = 40.0", f"duration = {duration!r}")
    path = folder / f"exp1-{duration:g}.toml"
    path.write_text(text)
    return path


def measure(python: str, duration: float, folder: Path, *, post: bool = False) -> dict:
    """One run in a fresh process (with its replays, plots and report when ``post``): its JSON line."""
    out = folder / f"run-{duration:g}"
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    try:
        done = subprocess.run([python, "-c", _POST_CHILD if post else _CHILD, str(_scenario(folder, duration)),
                               str(out)],
                              capture_output=True, text=True, check=True, env=env, cwd=folder)
        answer = json.loads(done.stdout.strip().splitlines()[-1])
        if answer["status"].startswith("exit ") and answer["status"] != "exit 0":
            print(done.stderr[-2000:], file=sys.stderr)  # what the command said
        return answer
    finally:
        shutil.rmtree(out, ignore_errors=True)


def _row(label: str, duration: float, m: dict) -> str:
    size = sum(m["files"].values()) / 1e6
    return (f"{label:<8} {duration:>9g} {m['samples']:>10} {m['peak_rss_mb']:>10.0f} {m['wall_s']:>9.1f} "
            f"{m['loop_s']:>8.1f} {m['write_s']:>8.1f} {size:>9.0f}  {', '.join(sorted(m['files']))}")


def _post_row(label: str, duration: float, m: dict) -> str:
    files = m["files"]
    plots = sum(v for k, v in files.items() if k.startswith("plots/"))
    return (f"{label:<8} {duration:>9g} {m['peak_rss_mb']:>10.0f} {m['wall_s']:>9.1f} "
            f"{files.get('replay-viser.html', 0) / 1e6:>9.1f} {files.get('replay-meshcat.html', 0) / 1e6:>11.1f} "
            f"{files.get('report.html', 0) / 1e6:>10.1f} {plots / 1e6:>9.2f}  {m['status']}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--durations", type=float, nargs="+", default=[1000.0, 10000.0, 100000.0])
    p.add_argument("--baseline-python", help="another installation's python (the 'before')")
    p.add_argument("--baseline-max-gb", type=float, default=4.0,
                   help="skip baseline runs estimated above this peak (the before grows 0.17 GB per 1000 s; "
                        "with --post 0.79 GB)")
    p.add_argument("--post", action="store_true",
                   help="niswarm run with --replay viser,meshcat --plots --report: the outputs' memory and sizes")
    args = p.parse_args(argv)
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    if args.post:
        print(f"{'code':<8} {'duration':>9} {'peak MB':>10} {'wall s':>9} {'viser MB':>9} {'meshcat MB':>11} "
              f"{'report MB':>10} {'plots MB':>9}  status")
    else:
        print(f"{'code':<8} {'duration':>9} {'samples':>10} {'peak MB':>10} {'wall s':>9} {'loop s':>8} "
              f"{'write s':>8} {'files MB':>9}  files")
    row = _post_row if args.post else _row
    per_1000 = 0.79 if args.post else 0.17  # GB per 1000 s of the before
    with tempfile.TemporaryDirectory(prefix="niswarm-long-") as tmp:
        folder = Path(tmp)
        for duration in args.durations:
            if args.baseline_python:
                if duration * per_1000 / 1000 > args.baseline_max_gb:
                    print(f"{'before':<8} {duration:>9g}  skipped (≈ {duration * per_1000 / 1000:.0f} GB estimated)")
                else:
                    print(row("before", duration, measure(args.baseline_python, duration, folder, post=args.post)),
                          flush=True)
            print(row("after", duration, measure(sys.executable, duration, folder, post=args.post)), flush=True)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
