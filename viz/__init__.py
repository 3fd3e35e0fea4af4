"""niswarm.viz: replays (viser, meshcat static HTML), a live viewer and paper-style plots."""

from ._meshcat_replay import write_meshcat_replay
from ._plots import plot_eigenvalue_loci, plot_run
from ._recording import Frames, Recording, RecordingError, load_recording, resample

__all__ = [
    "Frames",
    "Recording",
    "RecordingError",
    "load_recording",
    "resample",
    "plot_run",
    "plot_eigenvalue_loci",
    "write_meshcat_replay",
]
