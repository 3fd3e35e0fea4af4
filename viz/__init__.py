"""niswarm.viz: replays (viser, meshcat static HTML), a live viewer and paper-style plots.

Names resolve lazily (PEP 562) so that ``niswarm --help`` does not import
matplotlib, meshcat and viser.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__all__ = [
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
]

_WHERE = {
    "Backend": "._cli",
    "write_replays": "._cli",
    "write_plots": "._cli",
    "serve_live": "._live",
    "write_meshcat_replay": "._meshcat_replay",
    "plot_run": "._plots",
    "plot_eigenvalue_loci": "._plots",
    "Frames": "._recording",
    "Recording": "._recording",
    "RecordingError": "._recording",
    "load_recording": "._recording",
    "resample": "._recording",
    "write_viser_replay": "._viser_replay",
}

if TYPE_CHECKING:
    from ._cli import Backend, write_replays
    from ._live import serve_live
    from ._meshcat_replay import write_meshcat_replay
    from ._plots import plot_eigenvalue_loci, plot_run
    from ._recording import Frames, Recording, RecordingError, load_recording, resample
    from ._viser_replay import write_viser_replay


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'niswarm.viz' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
