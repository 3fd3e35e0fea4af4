"""niswarm.viz: replays (viser, meshcat static HTML), a live viewer and paper-style plots.

Names resolve lazily (PEP 562) so that ``niswarm --help`` does not import
matplotlib, meshcat and viser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from niswarm.models import __version__

__all__ = [
    "__version__",
    "Backend",
    "Frames",
    "Recording",
    "RecordingError",
    "load_recording",
    "resample",
    "plot_run",
    "plot_eigenvalue_loci",
    "write_meshcat_replay",
    "write_viser_replay",
    "write_replays",
    "write_plots",
    "serve_live",
    "LiveViewer",
    "frame_times",
    "FRAME_BUDGET",
    "replay_fps",
    "replay_recording",
    "replay_note",
    "PLOT_ROWS",
    "plot_recording",
    "figure_trajectories",
    "figure_xi",
    "figure_errors",
    "figure_eigenvalue_loci",
    "loci_frequencies",
    "quadcopter_mesh",
    "replay_path",
    "register",
    "write_report",
    "report_html",
    "report_path",
    "EventKind",
    "TimelineEvent",
    "timeline_events",
    "write_run_outputs",
    "OutputKind",
    "OutputFiles",
    "OutputPool",
    "job_count",
    "freeze_layout",
]

_WHERE = {
    "Backend": "._cli",
    "write_replays": "._cli",
    "write_plots": "._cli",
    "serve_live": "._live",
    "LiveViewer": "._live",
    "frame_times": "._recording",
    "FRAME_BUDGET": "._recording",
    "replay_fps": "._recording",
    "replay_recording": "._recording",
    "replay_note": "._recording",
    "PLOT_ROWS": "._envelope",
    "plot_recording": "._envelope",
    "figure_trajectories": "._plots",
    "figure_xi": "._plots",
    "figure_errors": "._plots",
    "figure_eigenvalue_loci": "._plots",
    "loci_frequencies": "._plots",
    "quadcopter_mesh": "._mesh",
    "replay_path": "._cli",
    "register": "._cli",
    "write_meshcat_replay": "._meshcat_replay",
    "plot_run": "._plots",
    "plot_eigenvalue_loci": "._plots",
    "Frames": "._recording",
    "Recording": "._recording",
    "RecordingError": "._recording",
    "load_recording": "._recording",
    "resample": "._recording",
    "write_viser_replay": "._viser_replay",
    "write_report": "._report",
    "report_html": "._report",
    "report_path": "._report",
    "EventKind": "._report",
    "TimelineEvent": "._report",
    "timeline_events": "._report",
    "write_run_outputs": "._outputs",
    "OutputKind": "._outputs",
    "OutputFiles": "._outputs",
    "OutputPool": "._outputs",
    "job_count": "._outputs",
    "freeze_layout": "._plots",
}

if TYPE_CHECKING:
    from ._cli import Backend, replay_path, write_plots, write_replays
    from ._envelope import PLOT_ROWS, plot_recording
    from ._live import LiveViewer, serve_live
    from ._mesh import quadcopter_mesh
    from ._meshcat_replay import write_meshcat_replay
    from ._outputs import OutputFiles, OutputKind, OutputPool, job_count, write_run_outputs
    from ._plots import (
        figure_eigenvalue_loci,
        figure_errors,
        figure_trajectories,
        figure_xi,
        freeze_layout,
        loci_frequencies,
        plot_eigenvalue_loci,
        plot_run,
    )
    from ._recording import (
        FRAME_BUDGET,
        Frames,
        Recording,
        RecordingError,
        frame_times,
        load_recording,
        replay_fps,
        replay_note,
        replay_recording,
        resample,
    )
    from ._report import EventKind, TimelineEvent, report_html, report_path, timeline_events, write_report
    from ._viser_replay import write_viser_replay


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'niswarm.viz' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
