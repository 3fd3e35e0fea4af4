"""Submitting a sweep's cases to Dask and collecting their outcomes, in bounded memory.

Cases go to the cluster in tasks of one or more cases (:class:`Chunker`: several when
cases are short), at most ``2 x workers`` tasks in flight, the next ones made from the
spooled plan as earlier ones finish, so neither the client nor the scheduler ever holds
the whole sweep.  Each finished task's rows go to the journal at once.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ._cases import Case
from ._format import Keep
from ._journal import RowJournal
from ._prepare import SweepPlan
from ._progress import SweepProgress
from ._table import flat_row
from ._worker import CaseStatus, CaseTask, fmu_bytes, run_cases

__all__ = ["Chunker", "Collector", "keep_files", "submit_cases", "todo_cases"]

_START_TOPIC = "niswarm-case-start"
TARGET_TASK_S = 2.0
"""Cases per task are chosen so that a task takes about this long [s]."""
MAX_CASES_PER_TASK = 256


class _Starts:
    """How many times each case of this sweep began on a worker: the workers log an event
    when a case starts (``log_event``), the scheduler forwards it here.  A case that
    only sat queued on a worker that died is not counted (Dask's ``suspicious`` count
    would), a case that ran again on another worker or after raising is."""

    def __init__(self, client: Any, sweep_id: str) -> None:
        self._client, self._id = client, sweep_id
        self._counts: dict[int, int] = {}
        try:
            client.subscribe_topic(_START_TOPIC, self._event)
            self.enabled = True
        except Exception:  # an old or restricted scheduler: attempts are unknown
            self.enabled = False

    def _event(self, event: Any) -> None:
        _, msg = event
        if isinstance(msg, dict) and msg.get("sweep") == self._id:
            index = int(msg["case"])
            self._counts[index] = self._counts.get(index, 0) + 1

    def pop(self, index: int) -> int | None:
        """The case's attempts (at least 1: it finished), forgotten from here on."""
        if not self.enabled:
            return None
        return max(1, self._counts.pop(index, 0))

    def close(self) -> None:
        if self.enabled:
            with contextlib.suppress(Exception):
                self._client.unsubscribe_topic(_START_TOPIC)


@dataclass(slots=True)
class Chunker:
    """How many cases the next task gets.

    ``fixed`` (``cases_per_task``): always that many.  Otherwise one until a case has
    finished, then guided self-scheduling: ``ceil(remaining / (2 x workers))`` — half of
    each worker's fair share of what is left, so the tasks shrink as the sweep ends and
    the workers finish together — capped at a task of about :data:`TARGET_TASK_S` at the
    mean case time so far and at :data:`MAX_CASES_PER_TASK`.
    """

    workers: int
    fixed: int | None = None
    _seconds: float = 0.0
    _cases: int = 0

    def observe(self, case_wall_s: float | None) -> None:
        """Note one finished case's wall time on its worker [s]."""
        if case_wall_s is not None and math.isfinite(case_wall_s):
            self._seconds += case_wall_s
            self._cases += 1

    def size(self, remaining: int) -> int:
        if self.fixed is not None:
            return self.fixed
        if not self._cases:
            return 1
        mean = max(self._seconds / self._cases, 1e-6)
        guided = math.ceil(remaining / (2 * self.workers))
        return max(1, min(math.ceil(TARGET_TASK_S / mean), MAX_CASES_PER_TASK, guided))


def _failed_outcome(index: int, exc: BaseException) -> dict[str, Any]:
    from distributed import KilledWorker

    status = CaseStatus.LOST if isinstance(exc, KilledWorker) else CaseStatus.ERROR
    return {"index": index, "status": status.value, "detail": f"{type(exc).__name__}: {exc}"}


def keep_files(out: Path, index: int, outcome: Mapping[str, Any], keep: Keep) -> None:
    """Write a case's kept files under ``cases/<index>/`` (:class:`Keep`)."""
    import json

    from ..results import write_bytes_atomic, write_json, write_text_atomic

    if keep is Keep.NONE:
        return
    case_dir = out / "cases" / f"{index:06d}"
    if keep is Keep.RESULTS:
        for name, data in outcome.get("files", {}).items():
            write_bytes_atomic(case_dir / name, data)
        return
    if outcome.get("metrics") is not None:
        write_json(case_dir / "metrics.json", outcome["metrics"])
    if outcome.get("run_info"):
        write_text_atomic(case_dir / "run.json",
                          json.dumps(outcome["run_info"], indent=2, default=str) + "\n")


@dataclass(slots=True)
class Collector:
    """Turns outcomes into journal records (with the case's row), keeps the files asked
    for and counts progress; ``statuses`` is the only per-case state (a status each)."""

    out: Path
    plan: SweepPlan
    journal: RowJournal
    keep: Keep
    progress: SweepProgress
    statuses: dict[int, str] = field(default_factory=dict)
    ran: int = 0

    def add(self, pairs: Sequence[tuple[Case, dict[str, Any]]],
            attempts: Sequence[int | None]) -> None:
        """Record the outcomes of finished cases (one journal write)."""
        records = []
        for (case, outcome), tries in zip(pairs, attempts):
            index = case.index
            keep_files(self.out, index, outcome, self.keep)
            stored = {k: v for k, v in outcome.items() if k not in ("files", "run_info", "metrics")}
            stored |= {"attempts": tries, "spectral_radius": self.plan.spectral_radius(index)}
            row = flat_row(case, stored | {"metrics": outcome.get("metrics")})
            records.append({"index": index, "case_hash": self.plan.case_hash(index),
                            "status": stored["status"], "fmus": stored.get("fmus"),
                            "attempts": tries, "row": row})
        self.journal.append(records)
        for record in records:
            status = record["status"]
            self.statuses[record["index"]] = status
            self.ran += 1
            self.progress.case_finished(diverged=status == CaseStatus.DIVERGED.value,
                                        failed=status not in (CaseStatus.COMPLETED.value,
                                                              CaseStatus.DIVERGED.value))


def todo_cases(plan: SweepPlan, cases: Iterator[Case], done: Mapping[int, str], make_task: Any
          ) -> Iterator[tuple[Case, CaseTask]]:
    for case, scenario in zip(cases, plan.scenarios()):
        if case.index not in done:
            yield case, make_task(case, scenario)


def submit_cases(client: Any, plan: SweepPlan, todo: Iterator[tuple[Case, CaseTask]],
                 remaining: int, collector: Collector, chunker: Chunker, *, retries: int,
                 sweep_id: str, every: Any = None) -> None:
    """Run ``todo`` (``remaining`` cases) on the cluster and collect every outcome.

    ``every`` (a callable) is called after each finished task (e.g. to refresh the
    tables now and then).
    """
    from distributed import as_completed

    if remaining <= 0:
        return
    # Each FMU's bytes travel inside a small task (not scattered data): the scheduler keeps
    # its spec, so when a worker holding the bytes dies they are recomputed, not lost.
    blobs = {sha: client.submit(fmu_bytes, path.read_bytes(), key=f"niswarm-fmu-{sha}", pure=False)
             for sha, path in plan.store.files.items()}
    window = 2 * chunker.workers
    in_flight: dict[Any, list[tuple[Case, CaseTask]]] = {}
    queue = as_completed()
    starts = _Starts(client, sweep_id)

    def submit_more() -> None:
        nonlocal remaining
        while len(in_flight) < window and remaining > 0:
            chunk = [pair for _, pair in zip(range(chunker.size(remaining)), todo)]
            if not chunk:
                remaining = 0
                return
            remaining -= len(chunk)
            tasks = [t for _, t in chunk]
            shas = sorted({sha for t in tasks for sha in plan.store.cases[t.index].shas})
            first = tasks[0].index
            key = f"niswarm-case-{first}-{len(tasks)}-{plan.case_hash(first)[:16]}"
            fut = client.submit(run_cases, tasks, {sha: blobs[sha] for sha in shas}, key=key,
                                retries=retries, pure=False)
            in_flight[fut] = chunk
            queue.add(fut)

    try:
        submit_more()
        for fut in queue:
            chunk = in_flight.pop(fut)
            try:
                outcomes = fut.result()
            except Exception as exc:  # lost worker, or the task function raised
                outcomes = [_failed_outcome(t.index, exc) for _, t in chunk]
            fut.release()
            for outcome in outcomes:
                chunker.observe(outcome.get("case_wall_s"))
            collector.add([(case, o) for (case, _), o in zip(chunk, outcomes)],
                          [starts.pop(case.index) for case, _ in chunk])
            if every is not None:
                every()
            submit_more()
    finally:
        starts.close()
        for fut in in_flight:
            fut.cancel()
