"""``niswarm run SCENARIO --out DIR``."""

from __future__ import annotations

import argparse
import enum
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from niswarm.fmus import FmuBuildError

from ..master._algorithm import AlgorithmKind
from ..master._execution import StatusKind
from ..scenario._load import load_scenario
from ..scenario._format import PlantKind, ReplayBackend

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

    loaded = load_scenario(args.scenario, allow_unstable=args.allow_unstable)
    out: Path = args.out or Path("runs") / loaded.scenario.name
    try:
        result = run_scenario(loaded, out_dir=out, plant=args.plant, algorithm=args.algorithm,
                              progress=not args.quiet, allow_unstable=args.allow_unstable)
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
    p.add_argument("--allow-unstable", action="store_true",
                   help="run even when the stability certificate says the run diverges")
    p.set_defaults(handler=_cmd_run)
