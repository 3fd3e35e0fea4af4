"""``niswarm run SCENARIO --out DIR``."""

from __future__ import annotations

import argparse
import contextlib
import enum
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from niswarm.fmus import FmuBuildError

from ..master import AUTO_THREADS_MIN_AGENTS, AlgorithmKind, StatusKind, terminate_as_interrupt
from ..scenario import PlantKind, ReplayBackend, load_scenario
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


@dataclass(frozen=True, slots=True)
class _Wanted:
    """The outputs asked for (command line over the scenario's ``[outputs]``)."""

    replay: tuple[ReplayBackend, ...]
    plots: bool
    report: bool

    def any(self) -> bool:
        return bool(self.replay or self.plots or self.report)


def _post(pool: Any, out: Path, wanted: _Wanted, recorded: bool) -> dict[str, float]:
    """Write the replays, plots and report on ``pool`` (a :class:`niswarm.viz.OutputPool`: the
    jobs in parallel, the report's work shared with the others); print every file, and the
    replays' frame rate when the frame budget lowered it.
    Without a recording there is nothing to replay or plot: the report alone.

    Returns:
        Wall time [s] of each output (``replay viser``, ``plots``, ``report`` ...).
    """
    from niswarm import viz

    times: dict[str, float] = {}
    for output in pool.write(out, replays=wanted.replay if recorded else (), plots=recorded and wanted.plots,
                             report=wanted.report):
        label = {viz.OutputKind.PLOTS: "plot", viz.OutputKind.REPORT: "report"}.get(output.kind, "replay")
        for path in output.paths:
            print(f"{label}: {path}")
        times[output.kind.value] = output.seconds
    note = viz.replay_note(out) if recorded and (wanted.replay or wanted.report) else ""
    if note:
        print(f"replay: {note}")
    return times


def _summary(scenario: Path, result: Any, out: Path) -> str:
    """One line: the status, the simulated time, both wall times named, the results folder."""
    s = result.status
    simulated = result.run_info.get("simulated_time_s", 0.0)
    loop = result.run_info.get("loop_wall_time_s", 0.0)
    return (f"{scenario}: {s} — {s.steps_completed} steps ({simulated:g} s simulated); run "
            f"{result.wall_time_s:.2f} s wall (set-up and loop), loop {loop:.3f} s: real-time factor "
            f"{result.real_time_factor:.2f}x; results in {out}")


def _csv_note(choice: bool | None, result: Any, out: Path) -> str | None:
    """Why a run with a recording has no results.csv (the default skips a large table)."""
    from ..results import CSV_AUTO_VALUES, csv_columns

    rec = result.recording
    if choice is not None or rec is None or not rec.t.size or (out / "results.csv").is_file():
        return None
    return (f"results.csv not written: {rec.n:,} rows x {csv_columns(rec)} columns is more than "
            f"{CSV_AUTO_VALUES:,} values (results.npz holds every array; [outputs] csv = true writes it)")


def _missing_outputs(out: Path, wanted: _Wanted, recorded: bool) -> None:
    """After Ctrl-C while the outputs were written: which are missing, and the commands that
    write them (the run's results are complete and published)."""
    missing: list[tuple[str, str]] = []
    if recorded:
        missing += [(f"{out / f'replay-{b.value}.html'}", f"niswarm replay {out} --backend {b.value}")
                    for b in wanted.replay if not (out / f"replay-{b.value}.html").is_file()]
        if wanted.plots and not (out / "plots").is_dir():
            missing.append((f"{out / 'plots'}", f"niswarm plot {out}"))
    if wanted.report and not (out / "report.html").is_file():
        missing.append((f"{out / 'report.html'}", f"niswarm report {out}"))
    print(f"interrupted while writing the outputs; the results in {out} are complete", file=sys.stderr)
    for path, command in missing:
        print(f"  missing {path}: write it with `{command}`", file=sys.stderr)


def _output_pool(wanted: _Wanted, jobs: int | None) -> contextlib.AbstractContextManager[Any]:
    """Worker processes for the outputs, started now so they import matplotlib while the run
    simulates (:class:`niswarm.viz.OutputPool`); a null context when no output is wanted."""
    if not wanted.any():
        return contextlib.nullcontext()
    from niswarm import viz

    count = viz.job_count(replays=wanted.replay, plots=wanted.plots, report=wanted.report)
    return viz.OutputPool(jobs=min(jobs or os.cpu_count() or 1, count), figures=wanted.plots or wanted.report)


def _print_times(stages: dict[str, float], post_wall: float | None, total: float) -> None:
    parts = ", ".join(f"{name} {seconds:.2f} s" for name, seconds in stages.items())
    tail = f"; outputs together {post_wall:.2f} s" if post_wall is not None else ""
    print(f"stage times: {parts}{tail}; total {total:.2f} s")


def _cmd_run(args: argparse.Namespace) -> int:
    """``niswarm run``: SIGTERM is Ctrl-C from here to the end (exit 130, one line, never a
    kill), and a signal whose exception was swallowed is raised again before the exit code."""
    with terminate_as_interrupt() as latch:
        code = _run(args)
        latch.check()
    return code


def _run(args: argparse.Namespace) -> int:
    from .. import run_scenario

    started = getattr(args, "started", None)
    t_load = time.perf_counter()
    stages = {"imports": t_load - started} if started is not None else {}
    # with --plant, the scenario is validated (and certified) as it flies: switched
    loaded = load_scenario(args.scenario, allow_unstable=args.allow_unstable, plant=args.plant)
    stages["load"] = time.perf_counter() - t_load
    out: Path = args.out or Path("runs") / loaded.scenario.name
    outputs = loaded.scenario.outputs
    wanted = _Wanted(tuple(args.replay if args.replay is not None else outputs.replay),
                     args.plots or outputs.plots, args.report)
    with _output_pool(wanted, args.jobs) as pool:
        try:
            result = run_scenario(loaded, out_dir=out, plant=args.plant, algorithm=args.algorithm,
                                  progress=not args.quiet, allow_unstable=args.allow_unstable,
                                  cache=not args.no_cache, threads=args.threads)
        except FmuBuildError as exc:
            print(f"{args.scenario}: cannot build the FMUs it needs: {exc}", file=sys.stderr)
            return 1
        s = result.status
        if not args.quiet:
            print(_summary(args.scenario, result, out))
            if (note := _csv_note(outputs.csv, result, out)) is not None:
                print(note)
        if s.kind is not StatusKind.COMPLETED:
            print(f"run {s}", file=sys.stderr)
        stages |= result.stage_times_s
        post_wall = None
        recorded = result.recording is not None
        if (recorded and (wanted.replay or wanted.plots)) or wanted.report:
            t0 = time.perf_counter()
            try:
                stages |= _post(pool, out, wanted, recorded)
            except KeyboardInterrupt:  # the workers end at once; main() exits 130
                _missing_outputs(out, wanted, recorded)
                raise
            post_wall = time.perf_counter() - t0
    if args.verbose:
        _print_times(stages, post_wall, time.perf_counter() - (started if started is not None else t_load))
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
                   help="print the wall time of each stage (imports, load, check, build, simulate, write, "
                        "each replay, plots, report) and the total")
    p.add_argument("--threads", type=positive_int, default=None,
                   help=f"threads stepping the FMU instances (default: one per core from "
                        f"{AUTO_THREADS_MIN_AGENTS} agents up, else 1; results are identical)")
    p.add_argument("--jobs", type=positive_int, default=None,
                   help="worker processes for the replays, plots and report (default: the CPU count; 1: none)")
    p.add_argument("--no-cache", action="store_true",
                   help="compile every FMU instead of taking unchanged ones from the build cache "
                        "(also NISWARM_NO_CACHE=1; NISWARM_CACHE_DIR moves the cache)")
    p.add_argument("--allow-unstable", action="store_true",
                   help="run even when the stability certificate says the run diverges")
    p.set_defaults(handler=_cmd_run)
