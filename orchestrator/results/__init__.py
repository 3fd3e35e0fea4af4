"""niswarm.orchestrator.results: the results contract of a run.

Stage 4 of a run.  A run directory holds:

- ``results.npz`` (numpy, no pickles): ``t`` (n,) [s]; ``agents`` (m,), ``groups`` (m,)
  group index, ``group_names``, ``targets`` (τ,) names; ``y``, ``e``, ``xi``, ``h``, ``c``
  (n, m, 3) [m]; ``u`` (n, m, 3) [m/s²]; ``r`` (n, τ, 3) [m]; optional ``q`` (n, m, 4)
  wxyz, ``thrust`` (n, m, 4) [N] and ``failed_at`` (m,) [s] (NaN: never fails);
- ``results.csv`` (one column per scalar signal), ``metrics.json``, and ``run.json`` (the
  scenario as run, status, versions, FMU hashes, timing) — the last word on the folder.

:class:`Recording` is the in-memory form of ``results.npz`` (what the recorder makes,
the writer stores, :func:`load_recording` reads back and ``niswarm.viz`` draws);
:class:`Results` reads a whole run directory; :class:`RecordingRows` reads ``results.npz``
by rows (chunks, or chosen rows: what the viewers draw of a long run).
"""

from ._atomic import atomic_writer, write_bytes_atomic, write_text_atomic
from ._chunked_metrics import compute_metrics_chunked
from ._failure_metrics import GROUND_TOLERANCE, failure_metrics, failure_recording
from ._metrics import MOVING_AVERAGE_S, THRESHOLDS, CommandLimits, compute_metrics
from ._metrics_schema import (
    AgentFigures,
    BrokenAssumption,
    FailureEntry,
    GroupFigures,
    GroupSegment,
    RunMetrics,
    Segment,
    Steady,
    metrics_model,
)
from ._publish import HELD_SIGNALS, RunFolderError, StagedRun, check_run_folder, signals_held
from ._reader import RESULT_FILES, Results
from ._recording import Recording, RecordingError, load_recording
from ._rows import RecordingRows, open_rows
from ._spool import RecordingSpool, SpooledRecording, mapped_recording, write_csv_spooled, write_npz_spooled
from ._stage_metrics import MetricsContext, StageMetrics, merge_stage_metrics
from ._writer import CSV_AUTO_VALUES, csv_columns, csv_wanted, write_csv, write_csv_chunks, write_json, write_npz

__all__ = [
    "AgentFigures", "BrokenAssumption", "FailureEntry", "GroupFigures", "GroupSegment", "RunMetrics",
    "Segment", "Steady", "metrics_model",
    "CommandLimits", "GROUND_TOLERANCE", "MetricsContext", "MOVING_AVERAGE_S", "StageMetrics",
    "failure_metrics", "failure_recording", "merge_stage_metrics", "RESULT_FILES", "Recording", "RecordingError",
    "RecordingRows", "Results", "RunFolderError", "StagedRun", "THRESHOLDS", "atomic_writer", "check_run_folder",
    "compute_metrics", "load_recording", "write_bytes_atomic", "write_csv", "write_json",
    "write_npz", "write_text_atomic",
    "CSV_AUTO_VALUES", "RecordingSpool", "SpooledRecording", "compute_metrics_chunked", "csv_columns",
    "csv_wanted", "mapped_recording", "open_rows", "write_csv_chunks", "write_csv_spooled", "write_npz_spooled",
    "HELD_SIGNALS", "signals_held",
]
