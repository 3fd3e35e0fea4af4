"""The Dask worker plugin that gives each worker process one :class:`FmuUnitCache` for all
its tasks (imported only where Dask distributed is installed: by the client that starts
a sweep, and on the workers).

Without it a task's cases share the FMU files opened once per task (the per-task cache of
:func:`run_cases`); the plugin widens that to the worker's life, so a sweep of short cases
in tasks of one case (the first tasks, and the last ones: at most half of each worker's
share of the remaining cases) opens each FMU file once per worker instead of once per task
(≈ 6 ms per file for ours: extraction and model description).  Each case still
instantiates, sets up and frees its own instances, and the binary is loaded only while an
instance exists, so a case computes exactly what a fresh run does.  Only for workers of one
thread: the cache is not made for concurrent cases (a worker with several threads keeps the
per-task cache).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from distributed import WorkerPlugin

from ..master import FmuUnitCache
from ._worker import UNITS_PLUGIN

__all__ = ["WorkerUnits"]


class WorkerUnits(WorkerPlugin):
    """One :class:`FmuUnitCache` per worker process, in the worker's local directory."""

    name = UNITS_PLUGIN
    idempotent = True  # registered again (a later sweep on a shared cluster): the first stays

    def __init__(self) -> None:
        self.cache: FmuUnitCache | None = None

    def setup(self, worker: Any) -> None:
        threads = getattr(worker, "nthreads", None) or getattr(getattr(worker, "state", None), "nthreads", 0)
        self.cache = (FmuUnitCache(Path(worker.local_directory) / "niswarm-units")
                      if threads == 1 else None)
