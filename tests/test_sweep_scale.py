"""Sweeps at scale (issue 22 item 5): several cases per task, FMU files shared by the cases
of a task (bit-identical to fresh runs), no validation on the workers, the streamed row
journal and tables, and resume from what the journal holds."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
from sweep_helpers import case_fmus, scale_sweep

from niswarm.orchestrator import run_scenario
from niswarm.orchestrator.master import FmuUnitCache
from niswarm.orchestrator.sweep import (
    RUN_DEPENDENT,
    CaseValidator,
    iter_cases,
    load_sweep,
    read_table,
    run_sweep,
)

ARRAYS = ("t", "y", "u", "xi", "e")


def test_shared_fmu_files_give_bit_identical_runs(tmp_path):
    """Four exp1_hardware cases (quadcopters, IMU estimator, wind; two sigmas, two seeds)
    run one after the other through one FmuUnitCache equal fresh runs exactly (every
    recorded array and metrics.json; tolerance: none), the cache opening each of the 3
    FMU files once; and the loop stays the C one."""
    path = scale_sweep(tmp_path, base="exp1_hardware.toml", repeats=2, duration=2.0, plant="quadcopter")
    loaded = load_sweep(path)
    validate = CaseValidator(loaded)
    scenarios = [validate(c)[0] for c in iter_cases(loaded)]
    ctrl = {}
    for sc in scenarios:  # one controller per sigma
        key = sc.scenario.controller.sigma
        ctrl.setdefault(key, case_fmus(sc, tmp_path / f"fmus{key:g}"))
    cache = FmuUnitCache(tmp_path / "units")
    for sc in scenarios:
        f = ctrl[sc.scenario.controller.sigma]
        shared = run_scenario(sc, fmus=f, allow_unstable=True, units=cache)
        fresh = run_scenario(sc, fmus=f, allow_unstable=True)
        assert shared.run_info["loop_path"] == fresh.run_info["loop_path"] == "c-block"
        for name in ARRAYS:
            a, b = getattr(shared.recording, name), getattr(fresh.recording, name)
            assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), name
        assert json.dumps(shared.metrics) == json.dumps(fresh.metrics)
        assert shared.run_info["fmus"] == fresh.run_info["fmus"]
    assert len(cache) == 2 * 3  # per sigma's folder: controller, plant, estimator


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) as c:
        yield c


@pytest.mark.slow
def test_cases_per_task_do_not_change_the_table_and_resume_reads_the_journal(cluster, tmp_path):
    """8 cases in tasks of 3 give the table of one case per task (all but the
    run-dependent columns); the journal has a line per case; then with 3 journal lines
    removed and a torn line appended, --resume runs exactly those 3 and the table is
    the same again."""
    path = scale_sweep(tmp_path, repeats=4, duration=2.0)
    loaded = load_sweep(path)
    one = run_sweep(loaded, tmp_path / "one", scheduler=cluster.scheduler_address, cases_per_task=1)
    three = run_sweep(loaded, tmp_path / "three", scheduler=cluster.scheduler_address,
                      cases_per_task=3)
    stable = lambda t: {k: v for k, v in t.items() if k not in RUN_DEPENDENT}  # noqa: E731
    first = read_table(one.out_dir)
    assert one.complete and three.complete and len(first["case"]) == 8
    assert stable(first) == stable(read_table(three.out_dir))
    journal = tmp_path / "three" / "rows.jsonl"
    lines = journal.read_text().splitlines(keepends=True)
    assert sorted(json.loads(x)["index"] for x in lines) == list(range(8))
    journal.write_text("".join(x for x in lines if json.loads(x)["index"] not in (1, 4, 6))
                       + '{"index": 1, "sta')
    again = run_sweep(loaded, tmp_path / "three", scheduler=cluster.scheduler_address, resume=True)
    assert (again.ran, again.skipped) == (3, 5)
    assert stable(read_table(again.out_dir)) == stable(first)
    info = json.loads((again.out_dir / "sweep.json").read_text())
    assert info["complete"] and [c["status"] for c in info["cases"]] == ["completed"] * 8


def _count_unit_opens() -> None:
    """On a worker: count FmuUnit.open calls (the FMU files opened: extract + model description)."""
    from niswarm.orchestrator.master import FmuUnit

    real, calls = FmuUnit.open.__func__, []
    FmuUnit.open = classmethod(lambda cls, path, **kw: calls.append(Path(path).name) or real(cls, path, **kw))
    FmuUnit.counted_opens = calls


def _unit_opens() -> list[str]:
    from niswarm.orchestrator.master import FmuUnit

    return list(FmuUnit.counted_opens)


@pytest.mark.slow
def test_a_worker_opens_each_fmu_file_once_for_all_its_tasks(tmp_path):
    """6 cases (2 sigmas x 3 seeds) in tasks of one case on one worker: the worker's FMU
    unit cache (the sweep's worker plugin) opens each FMU file once — 2 controllers and the
    double integrator, 3 opens for the 6 tasks (a cache per task opened 2 files per case:
    12)."""
    from distributed import Client, LocalCluster

    path = scale_sweep(tmp_path, repeats=3, duration=1.0)
    with (LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                       dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) as c,
          Client(c) as client):
        client.run(_count_unit_opens)
        result = run_sweep(load_sweep(path), tmp_path / "out", scheduler=c.scheduler_address,
                           cases_per_task=1)
        (opens,) = client.run(_unit_opens).values()
    assert result.complete and result.ran == 6
    assert sorted(opens) == ["double_integrator.fmu", "sni_controller.fmu", "sni_controller.fmu"]
