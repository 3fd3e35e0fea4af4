"""``niswarm run SCENARIO --out DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from niswarm.fmus import FmuBuildError

from ..master._algorithm import AlgorithmKind
from ..master._execution import StatusKind
from ..scenario._load import load_scenario
from ..scenario._format import PlantKind, ReplayBackend

__all__ = ["register"]

_EXIT = {StatusKind.COMPLETED: 0, StatusKind.FAILED: 1, StatusKind.INTERRUPTED: 130}


def _backends(text: str) -> tuple[ReplayBackend, ...]:
    try:
        return tuple(ReplayBackend(part.strip()) for part in text.split(",") if part.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"'--replay' takes a comma-separated list of {[b.value for b in ReplayBackend]} (got {text!r})")


def _post(out: Path, replay: tuple[ReplayBackend, ...], plots: bool, report: bool = False) -> None:
    if not replay and not plots and not report:
        return
    from niswarm import viz

    if replay:
        for path in viz.write_replays(out, list(replay)):
            print(f"replay: {path}")
    if plots:
        for path in viz.write_plots(out):
            print(f"plot: {path}")
    if report:
        print(f"report: {viz.write_report(out)}")


def _cmd_run(args: argparse.Namespace) -> int:
    from .._run import run_scenario

    loaded = load_scenario(args.scenario)
    out: Path = args.out or Path("runs") / loaded.scenario.name
    try:
        result = run_scenario(loaded, out_dir=out, plant=args.plant, algorithm=args.algorithm,
                              progress=not args.quiet)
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
    _post(out, tuple(replay) if recorded else (), recorded and (args.plots or outputs.plots), args.report)
    return _EXIT[s.kind]


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="co-simulate a scenario and write its results")
    p.add_argument("scenario", type=Path)
    p.add_argument("--out", type=Path, help="output folder (default runs/<scenario name>)")
    p.add_argument("--plant", type=PlantKind, choices=list(PlantKind),
                   help="use this plant for every agent (overrides the scenario)")
    p.add_argument("--algorithm", type=AlgorithmKind, choices=list(AlgorithmKind),
                   default=AlgorithmKind.SEQUENTIAL, help="master algorithm (default sequential)")
    p.add_argument("--replay", type=_backends, default=None,
                   help="write HTML replays when the run ends, e.g. viser,meshcat")
    p.add_argument("--plots", action="store_true", help="write the paper-style plots")
    p.add_argument("--report", action="store_true",
                   help="write DIR/report.html: certificate, graph, metrics, figures, 3D replay")
    p.add_argument("--quiet", action="store_true", help="no progress line, no summary")
    p.set_defaults(handler=_cmd_run)
