"""Running a sweep on Dask distributed: a LocalCluster by default, any scheduler by address.

Order of work: pass one over the cases (:func:`plan_sweep`: validate every one, all
problems at once; build each distinct FMU once; spool the validated scenarios), ship the
FMU bytes (one small task each), submit the unfinished cases in tasks of one or more
(at most two tasks per worker in flight), and collect outcomes as they finish — each
task's rows appended at once to the journal ``rows.jsonl`` (so an interrupted sweep
resumes where it stopped); ``sweep.csv``, ``sweep.parquet`` and ``sweep.json`` are written
from the journal, streamed, now and then while it runs and at the end.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import platform
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any

from ..master import terminate_as_interrupt
from ..results import atomic_writer
from ..scenario import Scenario
from ._cases import Case, iter_cases
from ._format import Keep
from ._journal import RowJournal
from ._load import LoadedSweep
from ._prepare import SweepPlan, plan_sweep
from ._progress import SweepProgress
from ._submit import Chunker, Collector, submit_cases, todo_cases
from ._table import write_tables
from ._worker import FINISHED, CaseStatus, CaseTask

__all__ = ["LOCAL_CLUSTER_CONFIG", "SweepDependencyError", "SweepResult", "local_cluster", "require_dask",
           "run_sweep"]

_DEFAULT_RETRIES = 2
_DASHBOARD_PROBE_S = 5.0
_TABLE_EVERY_S = 60.0  # the tables are refreshed at most this often while a sweep runs
_VERSIONED = ("niswarm", "fmpy", "casadi", "numpy", "scipy", "pydantic", "dask", "distributed",
              "pyarrow")


class SweepDependencyError(ImportError):
    """Dask distributed or pyarrow is not installed."""


def require_dask() -> None:
    """Import what a sweep needs or say what to install.

    Raises:
        SweepDependencyError: naming the missing package and ``pip install 'niswarm[sweep]'``.
    """
    for module in ("distributed", "pyarrow"):
        try:
            __import__(module)
        except ImportError as exc:
            raise SweepDependencyError(
                f"'niswarm sweep' needs Dask distributed and pyarrow ({module!r} is missing): "
                "pip install 'niswarm[sweep]'  (or: pip install 'dask[distributed]' pyarrow)"
            ) from exc


@dataclass(frozen=True, slots=True)
class SweepResult:
    """What a sweep produced.

    Attributes:
        out_dir: the sweep folder (``sweep.csv``, ``sweep.parquet``, ``sweep.json``, ...).
        cases: the sweep's number of cases.
        ran: cases run by this call; ``skipped``: finished cases reused by ``resume``.
        counts: cases per :class:`CaseStatus` value.
        scheduler: the scheduler address; ``dashboard``: its dashboard link (or None).
        wall_time_s: wall time of this call [s]; ``time_to_first_s``: from the call to
            the first finished case [s] (None when nothing ran); ``startup_s``: from the
            call until the cluster was ready (validation, FMU builds, cluster start);
            ``span_s``: from submitting the cases to the last outcome [s].
    """

    out_dir: Path
    cases: int
    ran: int
    skipped: int
    counts: dict[str, int]
    scheduler: str
    dashboard: str | None
    wall_time_s: float
    time_to_first_s: float | None
    startup_s: float = 0.0
    span_s: float = 0.0
    fmus: dict[str, str] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        """Whether every case finished (completed, diverged or failed)."""
        return sum(self.counts.get(s.value, 0) for s in FINISHED) == self.cases

    @property
    def rows(self) -> tuple[dict[str, Any], ...]:
        """One flat row per case with an outcome, in case order: the table, read from
        ``sweep.parquet`` (so the result holds nothing per case)."""
        from ._plots import read_table

        table = read_table(self.out_dir)
        names = list(table)
        return tuple(dict(zip(names, values)) for values in zip(*table.values()))


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in _VERSIONED:
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _valid(plan: SweepPlan) -> Callable[[Mapping[str, Any]], bool]:
    """Whether a journal record is a row of this sweep as planned (same case hash)."""
    def valid(record: Mapping[str, Any]) -> bool:
        index = int(record["index"])
        return 0 <= index < plan.count and record.get("case_hash") == plan.case_hash(index)

    return valid


def _finished(journal: RowJournal, plan: SweepPlan) -> dict[int, str]:
    """Status of every case with a finished row of this sweep (for ``resume``)."""
    finished = {s.value for s in FINISHED}
    return {i: status for i, (_, status) in journal.latest(_valid(plan)).items()
            if status in finished}


LOCAL_CLUSTER_CONFIG: Mapping[str, Any] = MappingProxyType({
    # Dask's statistical profiler samples every worker thread's stack every 10 ms (the
    # dashboard's profile page): CPU the workers need for their cases.
    "distributed.worker.profile.enabled": False,
    # every event loop's health check (default 20 ms), the system monitor (500 ms: the
    # dashboard's CPU and memory plots) and each nanny's memory poll of its worker (100 ms)
    "distributed.admin.tick.interval": "200ms",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
})
"""The Dask settings of the LocalCluster :func:`run_sweep` starts (a cluster given by
address keeps its own): an idle 2-worker cluster's background drops from ≈ 0.15 to ≈ 0.03
CPU-seconds per second (``benchmarks/sweep_scaling.py``), CPU the cases share on a small
machine."""


@contextlib.contextmanager
def local_cluster(workers: int | None = None) -> Iterator[Any]:
    """The LocalCluster :func:`run_sweep` starts without a scheduler address: ``workers``
    worker processes (default: the CPUs this process may use) of one thread each on
    127.0.0.1, with :data:`LOCAL_CLUSTER_CONFIG`; yields the ``distributed.LocalCluster``
    (pass its ``scheduler_address`` to :func:`run_sweep` to run several sweeps on it)."""
    import dask
    from distributed import LocalCluster

    n = workers or len(os.sched_getaffinity(0))
    with (dask.config.set(LOCAL_CLUSTER_CONFIG),
          LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                       dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) as cluster):
        yield cluster


@contextlib.contextmanager
def _client(*, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    from distributed import Client

    if scheduler is not None:
        with Client(scheduler) as client:
            yield client
        return
    with local_cluster(workers) as cluster, Client(cluster) as client:
        yield client


def _warm_up(client: Any) -> None:
    """Import the case code on every connected worker now, so the first cases do not pay
    the imports (numpy, scipy, casadi, fmpy) inside their own time, and give every worker
    (those joining later too) its FMU unit cache (the worker plugin)."""

    def load() -> None:
        import niswarm.orchestrator.sweep._worker  # noqa: F401

    client.run(load)
    from ._units_plugin import WorkerUnits

    # one FMU unit cache per worker for every task (kept on a shared cluster across sweeps)
    with contextlib.suppress(AttributeError, TypeError):  # an old client: the per-task cache
        client.register_plugin(WorkerUnits())


def _counts(statuses: Mapping[int, str], total: int) -> dict[str, int]:
    counts = {s.value: 0 for s in CaseStatus} | {"not run": 0}
    for status in statuses.values():
        counts[status] += 1
    counts["not run"] = total - len(statuses)
    return counts


def _task_maker(loaded: LoadedSweep, plan: SweepPlan, keep: Keep,
                sweep_id: str) -> Callable[[Case, Scenario], CaseTask]:
    def make(case: Case, scenario: Scenario) -> CaseTask:
        fmus = plan.store.cases[case.index]
        return CaseTask(index=case.index, scenario=scenario, base_source=str(loaded.base_source),
                        controller=fmus.controller, plants=fmus.plants, keep=keep,
                        divergence_m=loaded.spec.divergence_m, sweep_id=sweep_id,
                        estimator=fmus.estimator)

    return make


class _Tables:
    """Writes the tables and ``sweep.json`` from the journal: on :meth:`refresh` at most
    every :data:`_TABLE_EVERY_S` (or ten times as long as the last write took), and at
    the end."""

    def __init__(self, loaded: LoadedSweep, out: Path, plan: SweepPlan, journal: RowJournal,
                 t0: float) -> None:
        self.loaded, self.out, self.plan, self.journal, self.t0 = loaded, out, plan, journal, t0
        self.cluster: dict[str, Any] = {}
        self._last, self._cost = time.perf_counter(), 0.0

    def refresh(self) -> None:
        now = time.perf_counter()
        if now - self._last >= max(_TABLE_EVERY_S, 10.0 * self._cost):
            self.write()

    def write(self) -> dict[int, str]:
        """Write everything; return every case's status (from the journal)."""
        start = time.perf_counter()
        latest = self.journal.latest(_valid(self.plan))
        order = [latest[i][0] for i in sorted(latest)]
        write_tables(self.out, lambda: (r["row"] for r in self.journal.records(order)))
        statuses = {i: status for i, (_, status) in latest.items()}
        _write_sweep_json(self.loaded, self.out, self.plan, statuses, self.cluster,
                          time.perf_counter() - self.t0)
        self._last = time.perf_counter()
        self._cost = self._last - start
        return statuses


def run_sweep(loaded: LoadedSweep, out_dir: Path | str, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, keep: Keep = Keep.NONE,
              progress: bool = False, retries: int = _DEFAULT_RETRIES,
              cases_per_task: int | None = None) -> SweepResult:
    """Run every case of a sweep and write its results into ``out_dir``.

    Args:
        loaded: a sweep from :func:`load_sweep`.
        out_dir: the sweep folder (created).
        workers: LocalCluster worker processes (default: the CPUs this process may use);
            ignored with ``scheduler``.
        scheduler: address of a running Dask scheduler (``tcp://host:8786``); its workers
            need niswarm installed.  None: start a LocalCluster on 127.0.0.1.
        resume: reuse the journal's rows of finished cases (same case hash) instead of
            running them again.
        keep: per-case files to keep (:class:`Keep`).
        progress: print the dashboard address and a progress line on stderr.
        retries: Dask retries of a task whose function raised (a lost worker is
            rescheduled by Dask on its own, up to its ``allowed-failures``).
        cases_per_task: cases per Dask task; None: chosen from the case times so far
            (one at first, then guided self-scheduling capped at tasks of about 2 s;
            docs/sweep.md).

    Returns:
        A :class:`SweepResult`; failing, diverging or lost cases are rows with their
        status, never an exception.

    Raises:
        SweepError: when any case is invalid (every problem of every case).
        SweepDependencyError: when Dask distributed or pyarrow is missing.
        niswarm.fmus.FmuBuildError: when an FMU cannot be built.
        ValueError: ``cases_per_task`` < 1.
        KeyboardInterrupt: on Ctrl-C or SIGTERM (in the main thread); the unfinished cases
            are cancelled and the tables and ``sweep.json`` of the finished ones written
            first (``"complete": false``), so ``resume`` can continue.
    """
    require_dask()
    if cases_per_task is not None and not (isinstance(cases_per_task, int) and cases_per_task >= 1):
        raise ValueError(f"'cases_per_task' must be an integer >= 1 (got {cases_per_task!r})")
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    plan = plan_sweep(loaded, out)
    journal = RowJournal(out / "rows.jsonl", resume=resume)
    tables = _Tables(loaded, out, plan, journal, t0)
    try:
        done = _finished(journal, plan) if resume else {}
        bar = SweepProgress(total=plan.count, skipped=len(done), name=loaded.spec.name,
                            enabled=progress, t0=t0,
                            diverged=sum(s == CaseStatus.DIVERGED.value for s in done.values()),
                            failed=sum(s == CaseStatus.FAILED.value for s in done.values()))
        collector = Collector(out, plan, journal, keep, bar, dict(done))
        sweep_id = f"{platform.node()}-{os.getpid()}-{time.time_ns()}"  # our start events
        todo = todo_cases(plan, iter_cases(loaded, tables=False), done,
                          _task_maker(loaded, plan, keep, sweep_id))
        t_ready = t_end = t0
        try:
            with terminate_as_interrupt(), _client(workers=workers, scheduler=scheduler) as client:
                n_workers = len(client.scheduler_info(n_workers=-1)["workers"])
                tables.cluster = {"scheduler": client.scheduler.address,
                                  "dashboard": _dashboard(client), "workers": n_workers}
                if progress:
                    _announce(tables.cluster, plan.count - len(done), len(done))
                _warm_up(client)
                t_ready = time.perf_counter()
                bar.start()
                submit_cases(client, plan, todo, plan.count - len(done), collector,
                             Chunker(max(1, n_workers), cases_per_task), retries=retries,
                             sweep_id=sweep_id, every=tables.refresh)
                t_end = time.perf_counter()
        finally:
            statuses = tables.write()
    finally:
        journal.close()
        plan.discard()
    cluster = tables.cluster
    return SweepResult(out, plan.count, collector.ran, len(done), _counts(statuses, plan.count),
                       cluster.get("scheduler", ""), cluster.get("dashboard"),
                       time.perf_counter() - t0, bar.time_to_first_s, t_ready - t0,
                       max(0.0, t_end - t_ready), {sha: str(p) for sha, p in plan.store.files.items()})


def _dashboard(client: Any) -> str | None:
    """The dashboard's link, or None when the scheduler serves none (started without one,
    or bokeh missing: its HTTP server then answers the link with 404) or cannot be reached.
    Probed with a HEAD request, which the dashboard answers without rendering a page
    (405)."""
    import urllib.error
    import urllib.request

    try:
        link = str(client.dashboard_link)
        request = urllib.request.Request(link, method="HEAD")
        with urllib.request.urlopen(request, timeout=_DASHBOARD_PROBE_S):  # noqa: S310 (http)
            return link
    except urllib.error.HTTPError as exc:
        return None if exc.code == 404 else link
    except (OSError, ValueError):  # refused, unreachable, timed out
        return None


def _announce(cluster: Mapping[str, Any], todo: int, skipped: int) -> None:
    import sys

    dash = f"; dashboard: {cluster['dashboard']}" if cluster["dashboard"] else ""
    print(f"scheduler {cluster['scheduler']} with {cluster['workers']} worker(s){dash}",
          file=sys.stderr)
    print(f"{todo} case(s) to run" + (f", {skipped} finished before (resume)" if skipped else ""),
          file=sys.stderr)


def _write_sweep_json(loaded: LoadedSweep, out: Path, plan: SweepPlan,
                      statuses: Mapping[int, str], cluster: Mapping[str, Any], wall: float) -> None:
    """``sweep.json``, atomically; its per-case list is written case by case."""
    first = next(iter(iter_cases(loaded)), None)
    info = {
        "sweep": loaded.spec.model_dump(mode="json"), "sweep_file": str(loaded.source),
        "sweep_text": loaded.text, "base_scenario": str(loaded.base_source),
        "versions": _versions(), "fmus": plan.store.record(out), "cluster": dict(cluster),
        "reference_scenario": first.scenario if first else None,
        "counts": _counts(statuses, plan.count), "wall_time_s": wall,
        "complete": sum(s in {f.value for f in FINISHED} for s in statuses.values()) == plan.count
        and len(statuses) == plan.count}
    head = json.dumps(info, indent=2, default=str)
    with atomic_writer(out / "sweep.json") as handle:
        handle.write((head[:-2] + ',\n  "cases": [').encode())
        for k, case in enumerate(iter_cases(loaded, tables=False)):
            entry = {"case": case.index, "values": {p: v for p, v in case.values},
                     "repeat": case.repeat, "seed": case.seed,
                     "case_hash": plan.case_hash(case.index),
                     "fmus": list(plan.store.cases[case.index].shas),
                     "status": statuses.get(case.index, "not run")}
            handle.write((("," if k else "") + "\n    " + json.dumps(entry, default=str)).encode())
        handle.write(b"\n  ]\n}\n")
