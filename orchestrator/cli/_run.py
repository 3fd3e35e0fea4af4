"""``niswarm run SCENARIO --out DIR``."""

from __future__ import annotations

import argparse
import enum
import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import TypeVar

from niswarm.fmus import FmuBuildError

from ..master._algorithm import AlgorithmKind
from ..master._execution import StatusKind
from ..scenario._format import PlantKind, ReplayBackend
from ..scenario._load import load_scenario
from ._args import positive_int

__all__ = ["register"]

_EXIT = {StatusKind.COMPLETED: 0, StatusKind.FAILED: 1, StatusKind.INTERRUPTED: 130}

_E = TypeVar("_E", bound=enum.StrEnum)


def _choice(kind: type[_E], option: str) -> Callable[[str], _E]:
    """argparse ``type=`` for an enum that answers with the valid choices."""
    def parse(text: str) -> _E:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"'{option}' must be one of {', '.join(k.value for k in kind)} (got {text!r})"
            ) from None
    parse.__name__ = option  # argparse names the option by it in other errors
    return parse


def _backends(text: str) -> tuple[ReplayBackend, ...]:
    try:
        return tuple(ReplayBackend(part.strip()) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"'--replay' takes a comma-separated list of {[b.value for b in ReplayBackend]} (got {text!r})"
        ) from None


def _replay_job(out: Path, backend: ReplayBackend) -> tuple[list[Path], float]:
    """One replay (run in a worker process); its files and wall time [s]."""
    t0 = time.perf_counter()
    from niswarm import viz

    return viz.write_replays(out, [backend]), time.perf_counter() - t0


def _plots_job(out: Path) -> tuple[list[Path], float]:
    """The plots (run in a worker process); their files and wall time [s]."""
    t0 = time.perf_counter()
    from niswarm import viz

    return viz.write_plots(out), time.perf_counter() - t0


def _post(out: Path, replay: tuple[ReplayBackend, ...], plots: bool, report: bool = False, *,
          jobs_max: int | None = None) -> dict[str, float]:
    """Write the replays and plots, in up to ``jobs_max`` (default: the CPU count) worker
    processes when there are several (each imports only its own library), then the report;
    print every file.

    Returns:
        Wall time [s] of each job (``replay viser``, ``plots``, ``report`` ...).
    """
    jobs: list[tuple[str, Callable[..., tuple[list[Path], float]], tuple]] = [
        (f"replay {b.value}", _replay_job, (out, b)) for b in dict.fromkeys(replay)]
    if plots:
        jobs.append(("plots", _plots_job, (out,)))
    workers = min(len(jobs), jobs_max or os.cpu_count() or 1)
    if workers <= 1:
        results = [fn(*job_args) for _, fn, job_args in jobs]
    else:
        methods = multiprocessing.get_all_start_methods()
        context = multiprocessing.get_context("fork" if "fork" in methods else None)
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = [pool.submit(fn, *job_args) for _, fn, job_args in jobs]
            results = [f.result() for f in futures]
    times: dict[str, float] = {}
    for (name, _, _), (paths, seconds) in zip(jobs, results):
        kind = "plot" if name == "plots" else "replay"
        for path in paths:
            print(f"{kind}: {path}")
        times[name] = seconds
    if report:  # after the figures (it may use them)
        t0 = time.perf_counter()
        from niswarm import viz

        print(f"report: {viz.write_report(out)}")
        times["report"] = time.perf_counter() - t0
    return times


def _print_times(stages: dict[str, float], post_wall: float | None) -> None:
    parts = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in stages.items())
    tail = f"; replays and plots together {post_wall:.2f} s" if post_wall is not None else ""
    print(f"stage times: {parts}{tail}")


def _cmd_run(args: argparse.Namespace) -> int:
    from .._run import run_scenario

    # with --plant, run_scenario checks the certificate of the switched scenario
    loaded = load_scenario(args.scenario, allow_unstable=args.allow_unstable or args.plant is not None)
    out: Path = args.out or Path("runs") / loaded.scenario.name
    try:
        result = run_scenario(loaded, out_dir=out, plant=args.plant, algorithm=args.algorithm,
                              progress=not args.quiet, allow_unstable=args.allow_unstable,
                              cache=not args.no_cache, threads=args.threads)
    except FmuBuildError as exc:
        print(f"{args.scenario}: cannot build the FMUs it needs: {exc}", file=sys.stderr)
        return 1
    s = result.status
    if not args.quiet:
        print(f"{args.scenario}: {s} — {s.steps_completed} steps, wall {result.wall_time_s:.2f} s, "
              f"real-time factor {result.real_time_factor:.2f}x; results in {out}")
    if s.kind is not StatusKind.COMPLETED:
        print(f"run {s}", file=sys.stderr)
    outputs = loaded.scenario.outputs
    replay = args.replay if args.replay is not None else outputs.replay
    recorded = result.recording is not None
    stages = dict(result.stage_times_s)
    post_wall = None
    plots = recorded and (args.plots or outputs.plots)
    if (recorded and replay) or plots or args.report:
        t0 = time.perf_counter()
        stages |= _post(out, tuple(replay) if recorded else (), plots, args.report,
                        jobs_max=args.jobs)
        post_wall = time.perf_counter() - t0
    if args.verbose:
        _print_times(stages, post_wall)
    return _EXIT[s.kind]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="co-simulate a scenario and write its results")
    p.add_argument("scenario", type=Path)
    p.add_argument("--out", type=Path, help="output folder (default runs/<scenario name>)")
    p.add_argument("--plant", type=_choice(PlantKind, "--plant"),
                   metavar="{" + ",".join(k.value for k in PlantKind) + "}",
                   help="use this plant for every agent (overrides the scenario)")
    p.add_argument("--algorithm", type=_choice(AlgorithmKind, "--algorithm"),
                   metavar="{" + ",".join(k.value for k in AlgorithmKind) + "}",
                   default=AlgorithmKind.SEQUENTIAL, help="master algorithm (default sequential)")
    p.add_argument("--replay", type=_backends, default=None,
                   help="write HTML replays when the run ends, e.g. viser,meshcat")
    p.add_argument("--plots", action="store_true", help="write the paper-style plots")
    p.add_argument("--report", action="store_true",
                   help="write DIR/report.html: certificate, graph, metrics, figures, 3D replay")
    p.add_argument("--quiet", action="store_true", help="no progress line, no summary")
    p.add_argument("--verbose", action="store_true",
                   help="print the wall time of each stage (build, simulate, write, replays, plots)")
    p.add_argument("--threads", type=positive_int, default=1,
                   help="threads stepping the FMU instances (default 1; results are identical)")
    p.add_argument("--jobs", type=positive_int, default=None,
                   help="worker processes for the replays and plots (default: the CPU count)")
    p.add_argument("--no-cache", action="store_true",
                   help="compile every FMU instead of taking unchanged ones from the build cache "
                        "(also NISWARM_NO_CACHE=1; NISWARM_CACHE_DIR moves the cache)")
    p.add_argument("--allow-unstable", action="store_true",
                   help="run even when the stability certificate says the run diverges")
    p.set_defaults(handler=_cmd_run)
