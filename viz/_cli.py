"""``niswarm replay``, ``view``, ``plot`` and ``report`` (registered into the niswarm CLI)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from niswarm.orchestrator.results import Recording, RecordingError
from niswarm.orchestrator.scenario import ReplayBackend

from ._envelope import plot_recording
from ._recording import budget_note, replay_recording

__all__ = ["Backend", "register", "write_replays", "replay_path", "write_plots"]


Backend = ReplayBackend  # the scenario format's enum: one list of backends


def replay_path(directory: Path, backend: Backend) -> Path:
    """Default replay file: ``DIR/replay-<backend>.html``."""
    return Path(directory) / f"replay-{backend.value}.html"


def _write(recording: Recording, backend: Backend, out: Path, *, fps: float) -> Path:
    if backend is Backend.VISER:
        from ._viser_replay import write_viser_replay

        return write_viser_replay(recording, out, fps=fps)
    from ._meshcat_replay import write_meshcat_replay

    return write_meshcat_replay(recording, out, fps=fps)


def write_replays(directory: Path | str, backends: Sequence[Backend], *, fps: float = 30.0) -> list[Path]:
    """Write ``DIR/replay-<backend>.html`` for each backend from ``DIR/results.npz``; return the files."""
    directory = Path(directory)
    unknown = [b for b in backends if not isinstance(b, Backend)]
    if unknown:
        raise TypeError(f"'backends' must hold Backend members (got {unknown!r})")
    recording = replay_recording(directory, fps=fps)
    return [_write(recording, b, replay_path(directory, b), fps=fps) for b in dict.fromkeys(backends)]


def _loop(directory: Path) -> dict | None:
    """``run.json["loop"]`` (N(s), sigma, every L_ii) written by ``niswarm run``, if any."""
    try:
        return json.loads((directory / "run.json").read_text()).get("loop")
    except (FileNotFoundError, json.JSONDecodeError, AttributeError):
        return None


def write_plots(directory: Path | str, out_dir: Path | None = None) -> list[Path]:
    """The run's figures into ``out_dir`` (default ``DIR/plots``): trajectories, |xi|, |e|,
    and the eigenvalue loci when ``DIR/run.json`` records the loop.  A run of more than
    :data:`~niswarm.viz.PLOT_ROWS` samples is drawn from each series' per-bin minima and
    maxima (:func:`~niswarm.viz.plot_recording`)."""
    from ._plots import plot_figures, save_figure

    directory = Path(directory)
    out_dir = Path(out_dir) if out_dir is not None else directory / "plots"
    paths: list[Path] = []
    for stem, fig in plot_figures(plot_recording(directory), _loop(directory)).items():
        paths += save_figure(fig, out_dir / stem)
    return paths


def _load(directory: Path, *, fps: float) -> Recording | None:
    """What a replay at ``fps`` needs of the recording, or None after printing why it
    cannot be read."""
    try:
        return replay_recording(directory, fps=fps)
    except (FileNotFoundError, RecordingError) as exc:
        print(f"niswarm: {exc}", file=sys.stderr)
        return None


def _cmd_replay(args: argparse.Namespace) -> int:
    recording = _load(args.dir, fps=args.fps)
    if recording is None:
        return 2
    backend = Backend(args.backend)
    out = args.out if args.out is not None else replay_path(args.dir, backend)
    path = _write(recording, backend, out, fps=args.fps)
    note = budget_note(float(recording.t[0]), float(recording.t[-1]), fps=args.fps)
    print(f"replay: {path} ({path.stat().st_size / 1e6:.2f} MB{'; ' + note if note else ''})")
    return 0


def _cmd_view(args: argparse.Namespace) -> int:
    recording = _load(args.dir, fps=args.fps)
    if recording is None:
        return 2
    from ._live import serve_live

    serve_live(recording, host=args.host, port=args.port, fps=args.fps)
    return 0


def _cmd_plot(args: argparse.Namespace) -> int:
    try:
        paths = write_plots(args.dir, args.out)
    except (FileNotFoundError, RecordingError) as exc:
        print(f"niswarm: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"plot: {path}")
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from ._report import write_report

    path = write_report(args.dir, args.out, fps=args.fps)
    print(f"report: {path} ({path.stat().st_size / 1e6:.2f} MB)")
    return 0


def _fps(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'--fps' must be a number (got {text!r})") from None
    if not 0.0 < value <= 50.0:
        raise argparse.ArgumentTypeError(f"'--fps' must be in (0, 50] (got {text})")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``replay``, ``view``, ``plot`` and ``report`` to the ``niswarm`` command line."""
    p = subparsers.add_parser("replay", help="write a self-contained HTML replay of a run")
    p.add_argument("dir", type=Path, help="run directory holding results.npz")
    p.add_argument("--backend", choices=[b.value for b in Backend], default=Backend.VISER.value,
                   help=f"replay library (default {Backend.VISER.value})")
    p.add_argument("--out", type=Path, default=None, help="output file (default DIR/replay-<backend>.html)")
    p.add_argument("--fps", type=_fps, default=30.0, help="frames per second sampled (≤ 50, default 30)")
    p.set_defaults(handler=_cmd_replay)

    p = subparsers.add_parser("view", help="serve a run live in the browser (viser)")
    p.add_argument("dir", type=Path, help="run directory holding results.npz")
    p.add_argument("--port", type=int, default=8080,
                   help="TCP port (default 8080; 0: any free port); a busy port is an error")
    p.add_argument("--host", default="127.0.0.1",
                   help="bind address (default 127.0.0.1: this machine only; 0.0.0.0 or :: "
                        "serves every network interface); IPv6 addresses work, e.g. ::1")
    p.add_argument("--fps", type=_fps, default=30.0, help="frames per second sampled (≤ 50, default 30)")
    p.set_defaults(handler=_cmd_view)

    p = subparsers.add_parser("plot", help="write the paper-style figures (PNG and SVG)")
    p.add_argument("dir", type=Path, help="run directory holding results.npz")
    p.add_argument("--out", type=Path, default=None, help="output directory (default DIR/plots)")
    p.set_defaults(handler=_cmd_plot)

    p = subparsers.add_parser("report", help="write one self-contained HTML page of a run (report.html)")
    p.add_argument("dir", type=Path, help="run directory holding run.json")
    p.add_argument("--out", type=Path, default=None, help="output file (default DIR/report.html)")
    p.add_argument("--fps", type=_fps, default=30.0, help="frames per second of the embedded replay (≤ 50, default 30)")
    p.set_defaults(handler=_cmd_report)
