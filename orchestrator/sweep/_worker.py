"""What runs on a Dask worker: a few cases through the public API, with prebuilt FMUs.

A task holds one or more cases (several when cases are short, so the scheduler's
per-task cost is shared); their scenarios arrive validated (the client validated every
case before anything ran), so a worker does not validate them again, and the cases of
one task — and, with the worker plugin the sweep registers (``_units_plugin``), every task of
a worker — share the FMU files opened once (:class:`~niswarm.orchestrator.master.FmuUnitCache`):
each case still instantiates and frees its own FMU instances.

The FMUs arrive as bytes (one task per FMU holding them, moved by Dask to the workers
that need them and recomputed from its spec if a worker holding them dies); each worker
writes them once into its own scratch folder, content addressed by sha256 and verified,
so a case never builds an FMU and no shared filesystem is needed.
"""

from __future__ import annotations

import enum
import hashlib
import os
import socket
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from niswarm.fmus import BuiltFmu
from niswarm.models import PlantKind

from .. import RunResult, ScenarioFmus, run_scenario
from ..master import FmuUnitCache, StatusKind
from ..results import RESULT_FILES, write_bytes_atomic
from ..scenario import LoadedScenario, Scenario
from ._format import Keep

__all__ = ["UNITS_PLUGIN", "CaseStatus", "CaseTask", "FmuRef", "fmu_bytes", "run_case", "run_cases"]


class CaseStatus(enum.StrEnum):
    """How a case ended.

    ``completed``: ran to the end, tracking error below the sweep's ``divergence_m``;
    ``diverged``: ran (or failed) with non-finite or larger-than-``divergence_m`` errors,
    or an agent no ``[[failures]]`` entry fails crashed into the ground;
    ``failed``: an FMU or set-up error; ``interrupted``: stopped by the user; ``lost``:
    its worker died more often than Dask allows; ``error``: the case function raised.
    """

    COMPLETED = "completed"
    DIVERGED = "diverged"
    FAILED = "failed"
    INTERRUPTED = "interrupted"
    LOST = "lost"
    ERROR = "error"


FINISHED = frozenset({CaseStatus.COMPLETED, CaseStatus.DIVERGED, CaseStatus.FAILED})


@dataclass(frozen=True, slots=True)
class FmuRef:
    """A prebuilt FMU: its sha256 (hex), file name and model name."""

    sha256: str
    file_name: str
    model_name: str


@dataclass(frozen=True, slots=True)
class CaseTask:
    """Everything a worker needs to run one case (plain data, pickled to the worker).

    Attributes:
        index: the case index.
        scenario: the case's scenario record, validated on the client.
        base_source: the base scenario file (the record's source, as validation gave it).
        controller: our controller FMU, or None for a third-party one.
        plants: ``(plant kind, FMU)`` per built-in plant kind the case uses.
        estimator: the on-board estimator FMU (None: the case has none).
        keep: what to return besides the metrics.
        divergence_m: tracking error [m] above which a run counts as diverged.
        sweep_id: tells this sweep's start events (``attempts``) from other sweeps'.
    """

    index: int
    scenario: Scenario
    base_source: str
    controller: FmuRef | None
    plants: tuple[tuple[str, FmuRef], ...]
    keep: Keep
    divergence_m: float
    sweep_id: str = ""
    estimator: FmuRef | None = None


def fmu_bytes(data: bytes) -> bytes:
    """The task that carries one FMU's bytes to the workers (returns them unchanged)."""
    return data


def _fmu_root() -> Path:
    try:
        from distributed import get_worker

        return Path(get_worker().local_directory) / "niswarm-fmus"
    except (ImportError, ValueError):  # not on a worker: a per-user temp folder
        return Path(tempfile.gettempdir()) / f"niswarm-fmus-{os.getuid()}"


def _materialise(ref: FmuRef, blobs: Mapping[str, bytes], root: Path) -> BuiltFmu:
    """The FMU's path in ``root/<sha256>/``, written (once, atomically) after checking
    the bytes hash to ``ref.sha256``."""
    path = root / ref.sha256 / ref.file_name
    if not path.is_file():
        data = blobs[ref.sha256]
        got = hashlib.sha256(data).hexdigest()
        if got != ref.sha256:
            raise ValueError(f"FMU {ref.file_name}: sha256 {got} != expected {ref.sha256}")
        write_bytes_atomic(path, data)
    return BuiltFmu(path=path, sha256=ref.sha256, model_name=ref.model_name)


def _log_start(task: CaseTask) -> None:
    """Tell the client (through the scheduler's event log) that this case starts here."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not on a worker
        return
    worker.log_event("niswarm-case-start", {"sweep": task.sweep_id, "case": task.index})


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"{socket.gethostname()}:{os.getpid()}"


def _max_error(result: RunResult) -> float:
    rec = result.recording
    if rec is None or not rec.t.size:
        return float("nan")
    e = np.linalg.norm(rec.e, axis=2)
    if rec.failed_at is not None:  # a failed agent (it falls) is out of the run's figures
        until = np.where(np.isnan(rec.failed_at), np.inf, rec.failed_at)
        e = np.where(rec.t[:, None] < until[None, :], e, 0.0)
    return float(np.max(e)) if np.isfinite(e).all() else float("inf")


def _unplanned_crash(result: RunResult) -> bool:
    """Whether an agent crashed into the ground that no failure of the scenario brought down
    (the loop or the plant failed: the crashed agent's errors are out of max_e)."""
    crashed = {c["agent"] for c in (result.metrics or {}).get("crashes", ())}
    planned = {f["agent"] for f in result.run_info.get("failures", ())}
    return bool(crashed - planned)


def _status(result: RunResult, max_e: float, divergence_m: float) -> CaseStatus:
    kind = result.status.kind
    if kind is StatusKind.INTERRUPTED:
        return CaseStatus.INTERRUPTED
    if result.status.diverged or max_e > divergence_m or _unplanned_crash(result):
        return CaseStatus.DIVERGED
    return CaseStatus.COMPLETED if kind is StatusKind.COMPLETED else CaseStatus.FAILED


def _files(out: Path) -> dict[str, bytes]:
    return {name: (out / name).read_bytes() for name in RESULT_FILES if (out / name).is_file()}


UNITS_PLUGIN = "niswarm-fmu-units"
"""The name of the worker plugin holding a worker's FMU unit cache (``_units_plugin``)."""


def _worker_units() -> FmuUnitCache | None:
    """This Dask worker's FMU unit cache (None: not on a worker, or no plugin's cache)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):  # not on a worker
        return None
    return getattr(worker.plugins.get(UNITS_PLUGIN), "cache", None)


def run_cases(tasks: Sequence[CaseTask], blobs: Mapping[str, bytes]) -> list[dict[str, Any]]:
    """Run the cases of one task in order, sharing the FMU files opened once (for the
    worker's life with the worker plugin, else for the task); return their outcomes
    (:func:`run_case`) in the same order."""
    shared = _worker_units()
    if shared is not None:
        return [run_case(task, blobs, units=shared) for task in tasks]
    with tempfile.TemporaryDirectory(prefix="niswarm-units-") as tmp:
        units = FmuUnitCache(Path(tmp))
        return [run_case(task, blobs, units=units) for task in tasks]


def run_case(task: CaseTask, blobs: Mapping[str, bytes], *,
             units: FmuUnitCache | None = None) -> dict[str, Any]:
    """Run one case; return its outcome as plain data (status, metrics, timing, worker,
    with ``keep`` metrics or results ``run_info``, with ``keep = results`` the run
    directory's files as bytes).

    Args:
        task: the case.
        blobs: FMU bytes by sha256 (at least the ones ``task`` names).
        units: FMU files opened by the task's earlier cases (None: open them here).

    Returns:
        ``{"index", "status", "detail", "steps_completed", "n_steps", "metrics",
        "max_e_norm_m", "wall_time_s", "real_time_factor", "case_wall_s", "case_cpu_s", "worker",
        "fmus", "run_info", "files"}``.
    """
    t0, cpu0 = time.perf_counter(), time.thread_time()
    _log_start(task)
    loaded = LoadedScenario(task.scenario, Path(task.base_source), "")  # validated: not again
    root = _fmu_root()
    fmus = ScenarioFmus(
        controller=_materialise(task.controller, blobs, root) if task.controller else None,
        plants={PlantKind(k): _materialise(ref, blobs, root) for k, ref in task.plants},
        estimator=_materialise(task.estimator, blobs, root) if task.estimator else None)
    files: dict[str, bytes] = {}
    if task.keep is Keep.RESULTS:
        with tempfile.TemporaryDirectory(prefix="niswarm-case-") as tmp:
            # a sweep maps the unstable region on purpose; one thread per case: the
            # workers are the sweep's parallelism (the default would take every core)
            result = run_scenario(loaded, out_dir=Path(tmp) / "run", fmus=fmus, allow_unstable=True,
                                  units=units, threads=1)
            files = _files(Path(tmp) / "run")
    else:
        result = run_scenario(loaded, fmus=fmus, allow_unstable=True, units=units, threads=1)
    max_e = _max_error(result)
    status = _status(result, max_e, task.divergence_m)
    return {
        "index": task.index, "status": status.value, "detail": result.status.detail,
        "steps_completed": result.status.steps_completed,
        "n_steps": int(result.run_info["n_steps"]),
        "metrics": dict(result.metrics) if result.metrics is not None else None,
        "max_e_norm_m": max_e, "wall_time_s": result.wall_time_s,
        "real_time_factor": result.real_time_factor,
        "case_wall_s": time.perf_counter() - t0, "case_cpu_s": time.thread_time() - cpu0,
        "worker": _worker_name(),
        "fmus": sorted(set(result.run_info["fmus"].values())),
        "run_info": dict(result.run_info) if task.keep is not Keep.NONE else None,
        "files": files}
