"""Sweep internals (issues 19 item 11 and 22 item 5): the streamed `--list` and the
seed cache counted at the validator, the progress line's counts, the streamed tables, the
row journal, the task sizes and the worker's run of validated records."""

from __future__ import annotations

import hashlib
import io
import json
import tracemalloc
from pathlib import Path

import pytest
from run_helpers import SCENARIOS
from sweep_helpers import case_fmus, scale_sweep

from niswarm.orchestrator import ekf_sizes, run_scenario
from niswarm.orchestrator.cli import main
from niswarm.orchestrator.sweep import CaseValidator, iter_cases, load_sweep, read_table
from niswarm.orchestrator.sweep._journal import RowJournal
from niswarm.orchestrator.sweep._prepare import plan_sweep
from niswarm.orchestrator.sweep._progress import SweepProgress
from niswarm.orchestrator.sweep._submit import Chunker
from niswarm.orchestrator.sweep._table import write_tables

BASE = f'scenario = "{SCENARIOS / "exp1.toml"}"'


def test_list_streams_cases_as_they_are_validated(tmp_path, monkeypatch, capsys):
    """`--list` of a 100,000-value axis prints each case as soon as it is validated: when
    the 40th validation is reached, 39 case lines are already out (before, every case was
    expanded and validated before the first line)."""
    from niswarm.orchestrator.sweep import _plan

    real, calls = _plan.loads_scenario, []

    class Enough(BaseException):  # not caught by the CLI's error handler
        pass

    def counted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 40:
            raise Enough
        return real(*args, **kwargs)

    monkeypatch.setattr(_plan, "loads_scenario", counted)
    path = tmp_path / "big.toml"
    path.write_text(f'name = "l"\n{BASE}\n[[axes]]\npath = "controller.sigma"\n'
                    'range = { start = 1, stop = 10, num = 100000 }\n')
    with pytest.raises(Enough):
        main(["sweep", str(path), "--list"])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 39 and lines[1].startswith("case 1: controller.sigma=1.00009")


def test_progress_counts_diverged_apart_from_failed():
    out = io.StringIO()
    bar = SweepProgress(total=4, skipped=0, name="p", stream=out, every_s=0.0)
    bar.case_finished(diverged=True)
    bar.case_finished(failed=True)
    bar.case_finished()
    bar.case_finished(diverged=True)
    assert "4/4 done, 2 diverged, 1 failed" in out.getvalue().splitlines()[-1]


def test_seed_monte_carlo_is_validated_once_per_table(tmp_path, monkeypatch):
    """50 repeats x 2 sigmas with derived seeds: 2 validations, and each case's record
    equals what validating it alone gives (field by field)."""
    from niswarm.orchestrator.sweep import _plan

    real, calls = _plan.loads_scenario, []
    monkeypatch.setattr(_plan, "loads_scenario", lambda *a, **k: calls.append(1) or real(*a, **k))
    loaded = load_sweep(scale_sweep(tmp_path, repeats=50))
    validate = CaseValidator(loaded)
    cases = list(iter_cases(loaded))
    records = [validate(c)[0] for c in cases]
    assert len(calls) == 2 and len(records) == 100
    base = loaded.base_source
    for case in (cases[0], cases[37], cases[99]):
        alone = real(case.scenario, base_dir=base.parent, file=base.name, allow_unstable=True)
        assert records[case.index].scenario == alone.scenario
        assert records[case.index].scenario.seed == case.seed != 0


def test_tables_are_streamed_and_equal_the_listed_ones(tmp_path):
    """20,000 rows written from a generator (two passes, row groups of 4096) give the same
    sweep.csv and sweep.parquet content as from the list; the Python heap's peak during a
    streamed write does not grow with the rows (20,000 against 60,000: within 1 MB; the
    60,000 rows themselves would be ~150 MB)."""

    def rows(n=20_000):
        for i in range(n):
            yield {"case": i, "repeat": 0, "x": i * 0.5, "status": "completed" if i % 7 else "failed",
                   "flag": i % 2 == 0, "mixed": [i] if i % 3 else 1.0, "n": i,
                   **{f"c{j}": float(i + j) for j in range(20)}, "worker": "w", "attempts": 1}

    listed = tmp_path / "listed"
    listed.mkdir()
    write_tables(listed, list(rows()))
    streamed = tmp_path / "streamed"
    streamed.mkdir()
    peaks = []
    for n in (60_000, 20_000):
        tracemalloc.start()
        write_tables(streamed, lambda n=n: rows(n))
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert abs(peaks[0] - peaks[1]) < 1e6 and max(peaks) < 30e6, peaks
    assert (listed / "sweep.csv").read_bytes() == (streamed / "sweep.csv").read_bytes()
    a, b = read_table(listed), read_table(streamed)
    assert a == b and a["mixed"][:3] == ["1.0", "[1]", "[2]"] and a["x"][3] == 1.5


def test_journal_drops_a_torn_line_and_keeps_the_last_of_each_case(tmp_path):
    path = tmp_path / "rows.jsonl"
    journal = RowJournal(path, resume=False)
    journal.append([{"index": 0, "status": "completed", "v": 1},
                    {"index": 1, "status": "failed", "v": 2}])
    journal.append([{"index": 1, "status": "completed", "v": 3}])
    journal.close()
    with path.open("ab") as f:
        f.write(b'{"index": 2, "status": "comp')  # a crash mid-write
    again = RowJournal(path, resume=True)
    latest = again.latest(lambda r: True)
    assert {i: s for i, (_, s) in latest.items()} == {0: "completed", 1: "completed"}
    assert [r["v"] for r in again.records([latest[0][0], latest[1][0]])] == [1, 3]
    again.append([{"index": 2, "status": "diverged"}])
    again.close()
    lines = path.read_text().splitlines()
    assert len(lines) == 4 and json.loads(lines[-1]) == {"index": 2, "status": "diverged"}
    assert RowJournal(path, resume=False).latest(lambda r: True) == {}


def test_chunker_sizes():
    """One case per task until a case finished; then guided self-scheduling,
    ceil(remaining / (2 x workers)), capped at ~2 s tasks and 256 cases; a fixed size wins
    (sizes computed by hand)."""
    c = Chunker(workers=2)
    assert c.size(1000) == 1
    for _ in range(4):
        c.observe(0.1)  # 2 s / 0.1 s: at most 20 cases
    assert (c.size(1000), c.size(40), c.size(9), c.size(5), c.size(4), c.size(1)) == (20, 10, 3, 2, 1, 1)
    c.observe(float("nan"))
    assert c.size(1000) == 20
    quick = Chunker(workers=3)
    quick.observe(0.001)  # 2000 cases of 2 s: the 256 cap
    assert (quick.size(100_000), quick.size(1000), quick.size(13)) == (256, 167, 3)
    assert Chunker(workers=2, fixed=7).size(3) == 7


def _task_sizes(cases: int, workers: int, case_s: float) -> list[int]:
    """The task sizes submit_cases asks for, in order: a window of 2 x workers tasks, one
    more each time one finishes (every case taking ``case_s``)."""
    chunker, remaining, sizes, in_flight = Chunker(workers=workers), cases, [], []
    while remaining or in_flight:
        while len(in_flight) < 2 * workers and remaining:
            sizes.append(min(chunker.size(remaining), remaining))
            remaining -= sizes[-1]
            in_flight.append(sizes[-1])
        for _ in range(in_flight.pop(0)):
            chunker.observe(case_s)
    return sizes


def test_chunker_splits_a_short_sweep_into_shrinking_tasks():
    """The benchmark's 16 Exp 1 cases (~0.09 s each): 2 workers get 11 tasks (was 16 of
    one case), 1 worker 6 (was 12), the last ones of one case; by hand from the rule."""
    assert _task_sizes(16, 2, 0.09) == [1, 1, 1, 1, 3, 3, 2, 1, 1, 1, 1]
    assert _task_sizes(16, 1, 0.09) == [1, 1, 7, 4, 2, 1]
    assert sum(_task_sizes(1000, 4, 0.5)) == 1000 and max(_task_sizes(1000, 4, 0.5)) == 4  # 2 s cap


def test_worker_runs_validated_records_without_validating(tmp_path, monkeypatch):
    """run_cases on two tasks: no scenario validation on the worker side (the validator
    is made to fail), and the outcomes equal run_scenario's metrics."""
    from niswarm.orchestrator.sweep import _worker
    from niswarm.orchestrator.sweep._worker import CaseTask, FmuRef, run_cases

    loaded = load_sweep(scale_sweep(tmp_path, repeats=1))
    validate = CaseValidator(loaded)
    cases = list(iter_cases(loaded))
    records = [validate(c)[0] for c in cases]
    built = {}
    tasks = []
    for case, rec in zip(cases, records):
        f = case_fmus(rec, tmp_path / f"f{case.index}")
        refs = {f.controller.sha256: f.controller.path, **{b.sha256: b.path for b in f.plants.values()}}
        built.update(refs)
        tasks.append(CaseTask(case.index, rec.scenario, str(loaded.base_source),
                              FmuRef(f.controller.sha256, f.controller.path.name, f.controller.model_name),
                              tuple((k.value, FmuRef(b.sha256, b.path.name, b.model_name))
                                    for k, b in f.plants.items()),
                              _worker.Keep.NONE, loaded.spec.divergence_m))

    def refuse(*_a, **_k):
        raise AssertionError("validated again on the worker")

    monkeypatch.setattr("niswarm.orchestrator.scenario.loads_scenario", refuse)
    monkeypatch.setattr(_worker, "loads_scenario", refuse, raising=False)
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    outcomes = run_cases(tasks, {sha: p.read_bytes() for sha, p in built.items()})
    monkeypatch.undo()
    for rec, outcome in zip(records, outcomes):
        alone = run_scenario(rec, allow_unstable=True)
        assert outcome["status"] == "completed" and outcome["metrics"] == dict(alone.metrics)


def _counted_builds(monkeypatch, tmp: Path) -> dict[str, list]:
    """Replace the plan's FMU builders by fakes that count their calls (no compiler)."""
    from niswarm.fmus import BuiltFmu
    from niswarm.orchestrator.sweep import _prepare

    calls: dict[str, list] = {"fmu": [], "estimator": []}

    def fake(kind: str, name: str, out_dir: Path) -> BuiltFmu:
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / f"{name}.fmu"
        path.write_bytes(f"{kind} {name} {out_dir.name}".encode())
        return BuiltFmu(path=path, sha256=hashlib.sha256(path.read_bytes()).hexdigest(), model_name=name)

    def fake_fmu(model, out_dir, **_):
        calls["fmu"].append(model.name)
        return fake("fmu", model.name, out_dir)

    def fake_estimator(scenario, out_dir, **_):
        sizes = ekf_sizes(scenario)
        calls["estimator"].append(sizes)
        return fake("estimator", "cf_ekf_m{}_a{}".format(*sizes), out_dir)

    monkeypatch.setattr(_prepare, "build_fmu", fake_fmu)
    monkeypatch.setattr(_prepare, "build_estimator_fmu", fake_estimator)
    return calls


def test_crazyflie_ekf_estimators_are_built_once_per_size_for_the_sweep(tmp_path, monkeypatch):
    """A crazyflie-ekf sweep over two [lps] modes (no ranges: the 1-slot filter; TWR from the
    8 default anchors: 8 slots) x 3 derived seeds: the plan builds the estimator FMU once per
    size (2 builds for 6 cases; it was built per case in each worker's run before), the
    controller and the plant once each, and every case carries its own size's estimator."""
    calls = _counted_builds(monkeypatch, tmp_path)
    path = tmp_path / "ekf.toml"
    path.write_text(f"""
name = "ekf"
seed = 3
scenario = "{SCENARIOS / 'exp1_crazyflie.toml'}"
repeats = 3
seeds = "derived"
[overrides]
"simulation.duration" = 1.0
"estimator.kind" = "crazyflie-ekf"
[[axes]]
path = "lps.mode"
values = ["none", "twr"]
""")
    loaded = load_sweep(path)
    out = tmp_path / "out"
    out.mkdir()
    plan = plan_sweep(loaded, out)
    assert sorted(calls["estimator"]) == [(1, 1), (8, 8)]
    assert sorted(calls["fmu"]) == ["crazyflie", "sni_controller"]
    names = [plan.store.cases[c.index].estimator.model_name for c in iter_cases(loaded)]
    modes = [c.scenario["lps"]["mode"] for c in iter_cases(loaded)]
    assert names == [{"none": "cf_ekf_m1_a1", "twr": "cf_ekf_m8_a8"}[m] for m in modes]
    plan.discard()


def test_one_table_memo_holds_the_verdict_and_what_the_plan_derives(tmp_path, monkeypatch):
    """The plan's FMU set and radius live in the validator's memo (one LRU, not two): 2
    sigmas x 50 seeds are 2 validations, 2 certificate radii and 2 FMU sets for 100 cases."""
    from niswarm.orchestrator.sweep import _plan, _prepare

    _counted_builds(monkeypatch, tmp_path)
    real_validate, validations = _plan.loads_scenario, []
    monkeypatch.setattr(_plan, "loads_scenario", lambda *a, **k: validations.append(1) or real_validate(*a, **k))
    real_radius, radii = _prepare.scenario_spectral_radius, []
    monkeypatch.setattr(_prepare, "scenario_spectral_radius",
                        lambda sc, memo=None: radii.append(1) or real_radius(sc, memo))
    out = tmp_path / "out"
    out.mkdir()
    plan = plan_sweep(load_sweep(scale_sweep(tmp_path, repeats=50)), out)
    assert (len(validations), len(radii), plan.count) == (2, 2, 100)
    assert len({plan.store.cases[i] for i in range(100)}) == 2  # one FMU set per sigma
    assert not hasattr(_prepare, "_Memo")
    plan.discard()
