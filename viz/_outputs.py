"""A run's viewing outputs in one call: replays, plots and the report, in parallel, work shared.

``niswarm run … --replay viser,meshcat --plots --report`` writes four things that overlap:
the report embeds the meshcat replay page and inline SVGs of the very figures the plots
save as PNG and SVG.  :func:`write_run_outputs` (or :meth:`OutputPool.write`) runs one job
per replay, one per figure and one for the rest of the report (certificate, graph,
metrics, scenario) in up to ``jobs`` forked worker processes, longest first; the meshcat
job hands its page and each figure job its report SVG to the parent, which assembles the
report page.  Each figure is laid out once (:func:`~niswarm.viz.freeze_layout`) for its
PNG, its SVG and the report.  The files are the ones the separate commands write
(``niswarm replay``, ``plot``, ``report``; tests compare them).

``niswarm run`` enters an :class:`OutputPool` before the simulation, so the workers import
matplotlib on the core the run leaves idle; they ignore SIGINT (the parent ends them on
Ctrl-C, its own one-line exit).
"""

from __future__ import annotations

import enum
import importlib
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from niswarm.orchestrator.results import HELD_SIGNALS, signals_held, write_text_atomic

from ._cli import Backend, replay_path
from ._envelope import plot_recording
from ._recording import replay_recording

__all__ = ["OutputKind", "OutputFiles", "OutputPool", "job_count", "write_run_outputs"]


class OutputKind(enum.StrEnum):
    """One output of a run (the value is the stage name ``--verbose`` prints)."""

    REPLAY_VISER = "replay viser"
    REPLAY_MESHCAT = "replay meshcat"
    PLOTS = "plots"
    REPORT = "report"


_REPLAY_KINDS = {Backend.VISER: OutputKind.REPLAY_VISER, Backend.MESHCAT: OutputKind.REPLAY_MESHCAT}


@dataclass(frozen=True, slots=True)
class OutputFiles:
    """What one output wrote: its kind, its files and its wall time [s] (in its process; for
    the plots, the sum over their figures' jobs; for the report, its own job plus the
    assembly in the parent)."""

    kind: OutputKind
    paths: tuple[Path, ...]
    seconds: float


@dataclass(frozen=True, slots=True)
class _Done:
    """A job's answer: its files, wall time [s] and what it hands to the report (or None)."""

    paths: tuple[Path, ...]
    seconds: float
    payload: Any = None


def _viser_job(directory: Path, fps: float) -> _Done:
    t0 = time.perf_counter()
    from ._viser_replay import write_viser_replay

    path = write_viser_replay(replay_recording(directory, fps=fps), replay_path(directory, Backend.VISER), fps=fps)
    return _Done((path,), time.perf_counter() - t0)


def _meshcat_job(directory: Path, fps: float, hand_page: bool) -> _Done:
    t0 = time.perf_counter()
    from ._meshcat_replay import meshcat_html

    page = meshcat_html(replay_recording(directory, fps=fps), fps=fps)
    path = replay_path(directory, Backend.MESHCAT)
    write_text_atomic(path, page)
    return _Done((path,), time.perf_counter() - t0, page if hand_page else None)


def _figure_job(directory: Path, stem: str, hand_svg: bool) -> _Done:
    """One figure of the plots (``plots/<stem>.png`` and ``.svg``), and its report SVG."""
    t0 = time.perf_counter()
    from ._cli import _loop
    from ._plots import plot_figures, save_figure
    from ._report import report_svgs

    figures = plot_figures(plot_recording(directory), _loop(directory), only=(stem,))
    paths = save_figure(figures[stem], directory / "plots" / stem)
    return _Done(tuple(paths), time.perf_counter() - t0, report_svgs(figures) if hand_svg else None)


def _report_job(directory: Path, fps: float, want_svgs: bool, want_page: bool) -> _Done:
    """The report's parts; the figures' SVGs and the replay page too when no other job
    makes them (``want_*``)."""
    t0 = time.perf_counter()
    from ._report import report_parts, report_svgs

    parts = report_parts(directory)
    svgs, page = None, None
    if parts.recording_problem is None:
        if want_svgs:
            from ._cli import _loop
            from ._plots import plot_figures

            svgs = report_svgs(plot_figures(plot_recording(directory), _loop(directory)))
        if want_page:
            from ._meshcat_replay import meshcat_html

            page = meshcat_html(replay_recording(directory, fps=fps), fps=fps)
    return _Done((), time.perf_counter() - t0, (parts, svgs, page))


@dataclass(frozen=True, slots=True)
class _Job:
    kind: OutputKind
    fn: Callable[..., _Done]
    args: tuple[Any, ...]


def _jobs(directory: Path, replays: Sequence[Backend], plots: bool, report: bool, fps: float) -> list[_Job]:
    """The jobs, longest first (a pool hands them out in this order); the plots are one job
    per figure, so two workers share them evenly."""
    from ._cli import _loop
    from ._plots import plot_stems

    backends = list(dict.fromkeys(replays))
    out: list[_Job] = []
    if Backend.VISER in backends:
        out.append(_Job(OutputKind.REPLAY_VISER, _viser_job, (directory, fps)))
    if report:
        out.append(_Job(OutputKind.REPORT, _report_job,
                        (directory, fps, not plots, Backend.MESHCAT not in backends)))
    if Backend.MESHCAT in backends:
        out.append(_Job(OutputKind.REPLAY_MESHCAT, _meshcat_job, (directory, fps, report)))
    if plots:
        stems = plot_stems(_loop(directory))
        costly = sorted(stems, key=lambda stem: stem != "tracking_error")  # the log axis: the slowest figure
        out += [_Job(OutputKind.PLOTS, _figure_job, (directory, stem, report)) for stem in costly]
    return out


def _ignore_sigint() -> None:
    """Worker initialiser: Ctrl-C is the parent's to handle (it ends the workers); a worker
    must not die of it with a traceback of its own.  SIGTERM gets its default action back:
    the parent's (``niswarm run`` turns it into an interrupt) is not the worker's, and the
    pool ends its workers with SIGTERM.  The worker was forked with both signals blocked
    (:meth:`OutputPool.__enter__`), so one that arrived before this point (a Ctrl-C, or the
    pool's terminate while the worker still started) waits until the dispositions are
    the worker's own, and then ends it quietly."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):  # POSIX
        signal.pthread_sigmask(signal.SIG_UNBLOCK, HELD_SIGNALS)


def _warm_up(modules: tuple[str, ...]) -> None:
    """Import ``modules`` in a worker (while the parent still simulates)."""
    for name in modules:
        importlib.import_module(name)


_MATPLOTLIB = ("matplotlib.figure", "matplotlib.backends.backend_agg", "matplotlib.backends.backend_svg",
               "matplotlib.mathtext")


class OutputPool:
    """Worker processes for :meth:`write`, started early: enter it before the run, so that the
    workers import matplotlib (every figure job needs it) while the run simulates, on the
    core the run leaves idle.

    Use as a context manager; leaving it ends the workers (at once on an exception, e.g.
    Ctrl-C: the workers ignore SIGINT and leave it to this process).

    Args:
        jobs: worker processes at most (default: the CPU count); 1: no workers, every job
            runs in this process.
        figures: whether figures will be drawn (plots or report): then the workers import
            matplotlib at start.
    """

    def __init__(self, *, jobs: int | None = None, figures: bool = True) -> None:
        if jobs is not None and jobs < 1:
            raise ValueError(f"'jobs' must be >= 1 (got {jobs})")
        self._workers = min(jobs or os.cpu_count() or 1, _MAX_WORKERS)
        self._figures = figures
        self._pool: Any = None

    def __enter__(self) -> OutputPool:
        if self._workers > 1:
            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("fork" if "fork" in methods else None)
            # SIGINT and SIGTERM held while the pool forks: a worker inherits this process's
            # Python handlers (``niswarm run``'s raise) and would run them, traceback and all,
            # on a signal before its initialiser; held, such a signal waits for the worker's
            # own dispositions, and one sent to this process meanwhile is delivered after.
            # The pool's threads inherit the mask (the signals stay the main thread's).
            with signals_held():
                self._pool = context.Pool(self._workers, initializer=_ignore_sigint)
            if self._figures:
                for _ in range(self._workers):
                    self._pool.apply_async(_warm_up, (_MATPLOTLIB,))
        return self

    def __exit__(self, kind: type[BaseException] | None, *_: object) -> None:
        if self._pool is None:
            return
        if kind is None:
            self._pool.close()
        else:
            self._pool.terminate()
        self._pool.join()
        self._pool = None

    def run(self, jobs: list[_Job]) -> list[_Done]:
        """Each job's answer, in the order of ``jobs`` (here when there are no workers)."""
        if self._pool is None or len(jobs) <= 1:
            return [job.fn(*job.args) for job in jobs]
        pending = [self._pool.apply_async(job.fn, job.args) for job in jobs]
        return [p.get() for p in pending]

    def write(self, directory: Path | str, *, replays: Sequence[Backend] = (), plots: bool = False,
              report: bool = False, fps: float = 30.0) -> list[OutputFiles]:
        """Like :func:`write_run_outputs`, on this pool's workers."""
        directory = Path(directory)
        _check(replays, fps)
        from ._cli import _loop
        from ._plots import plot_stems

        todo = _jobs(directory, replays, plots, report, fps)
        done = _merge(todo, self.run(todo), plot_stems(_loop(directory)) if plots else ())
        if report:
            done[OutputKind.REPORT] = _assemble(directory, done)
        order = ([_REPLAY_KINDS[b] for b in dict.fromkeys(replays)] + [OutputKind.PLOTS] * plots
                 + [OutputKind.REPORT] * report)
        return [OutputFiles(kind, done[kind].paths, done[kind].seconds) for kind in order]


_MAX_WORKERS = 7  # the most jobs a run has: two replays, the report, four figures


def _check(replays: Sequence[Backend], fps: float) -> None:
    unknown = [b for b in replays if not isinstance(b, Backend)]
    if unknown:
        raise TypeError(f"'replays' must hold Backend members (got {unknown!r})")
    if not 0.0 < fps <= 50.0:
        raise ValueError(f"'fps' must be in (0, 50] (got {fps!r})")


def job_count(*, replays: Sequence[Backend] = (), plots: bool = False, report: bool = False) -> int:
    """How many jobs these outputs make at most (workers beyond it would idle)."""
    return len(set(replays)) + (4 if plots else 0) + int(report)


def _merge(jobs: list[_Job], answers: list[_Done], stems: Sequence[str]) -> dict[OutputKind, _Done]:
    """One answer per kind: the figure jobs' files in plot order, their times summed, their
    report SVGs in one mapping."""
    done: dict[OutputKind, _Done] = {}
    figures: dict[str, _Done] = {}
    for job, answer in zip(jobs, answers):
        if job.kind is OutputKind.PLOTS:
            figures[job.args[1]] = answer
        else:
            done[job.kind] = answer
    if figures:
        ordered = [figures[stem] for stem in stems if stem in figures]
        svgs = {fid: svg for a in ordered if a.payload for fid, svg in a.payload.items()}
        done[OutputKind.PLOTS] = _Done(tuple(p for a in ordered for p in a.paths), sum(a.seconds for a in ordered),
                                       svgs)
    return done


def _assemble(directory: Path, done: dict[OutputKind, _Done]) -> _Done:
    """The report page from the report job's parts and the other jobs' figures and page."""
    t0 = time.perf_counter()
    from ._report import assemble_report, report_path

    parts, svgs, page = done[OutputKind.REPORT].payload
    if OutputKind.PLOTS in done:
        svgs = done[OutputKind.PLOTS].payload
    if OutputKind.REPLAY_MESHCAT in done:
        page = done[OutputKind.REPLAY_MESHCAT].payload
    path = report_path(directory)
    write_text_atomic(path, assemble_report(parts, figures=svgs or {}, replay_page=page))
    return _Done((path,), done[OutputKind.REPORT].seconds + time.perf_counter() - t0)


def write_run_outputs(directory: Path | str, *, replays: Sequence[Backend] = (), plots: bool = False,
                      report: bool = False, jobs: int | None = None, fps: float = 30.0) -> list[OutputFiles]:
    """Write a run directory's replays (``replay-<backend>.html``), plots (``plots/``) and
    report (``report.html``), sharing work between them (see the module docstring).

    Args:
        directory: a run directory written by ``run_scenario`` (``results.npz`` and
            ``run.json``; the report alone needs only ``run.json``).
        replays: the replay backends (duplicates ignored).
        plots: write the figures (PNG and SVG).
        report: write the report page.
        jobs: worker processes at most (default: the CPU count); 1 runs every job here.
        fps: frames per second of the replays (the report's embedded one included), in (0, 50].

    Returns:
        One :class:`OutputFiles` per output, in the order replays, plots, report.

    Raises:
        TypeError: when ``replays`` holds something other than :class:`Backend` members.
        ValueError: when ``jobs`` < 1 or ``fps`` is out of range.
        FileNotFoundError, RecordingError: when the run directory lacks what an output needs.
    """
    if jobs is not None and jobs < 1:
        raise ValueError(f"'jobs' must be >= 1 (got {jobs})")
    _check(replays, fps)
    workers = min(jobs or os.cpu_count() or 1, max(1, job_count(replays=replays, plots=plots, report=report)))
    with OutputPool(jobs=workers, figures=plots or report) as pool:
        return pool.write(directory, replays=replays, plots=plots, report=report, fps=fps)
