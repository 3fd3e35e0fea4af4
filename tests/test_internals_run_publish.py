"""Interrupting the writing of a run's results never leaves files of two runs (issue 11.1)."""

from __future__ import annotations

from pathlib import Path

import pytest
from run_helpers import variant

import niswarm.orchestrator._run as run_module
from niswarm.orchestrator import PlantKind, Results, load_scenario, run_scenario
from niswarm.orchestrator.results import StagedRun, write_json

DI = PlantKind.DOUBLE_INTEGRATOR


def _interrupt_on(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Make writing ``name`` raise KeyboardInterrupt (Ctrl-C at that moment)."""
    def writer(path: Path, data: object) -> None:
        if Path(path).name == name:
            raise KeyboardInterrupt
        write_json(path, data)
    monkeypatch.setattr(run_module, "write_json", writer)


@pytest.mark.parametrize("name", ["metrics.json", "run.json"])
def test_ctrl_c_while_results_are_written_keeps_the_previous_run_whole(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str) -> None:
    short = {"duration = 40.0": "duration = 1.0", "t_start = 25.0": "t_start = 0.5"}
    exp1, exp2 = (variant(tmp_path, name, replace=short) for name in ("exp1", "exp2"))
    out = tmp_path / "run"
    run_scenario(load_scenario(exp1), out_dir=out, plant=DI)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    _interrupt_on(name, monkeypatch)
    with pytest.raises(KeyboardInterrupt):
        run_scenario(load_scenario(exp2), out_dir=out, plant=DI)
    # every file is still Exp 1's (4 agents), byte for byte; nothing of Exp 2 is there
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    res = Results(out)
    assert res.status == "completed" and len(res.recording.agents) == 4
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_publish_falls_back_to_two_renames_without_an_exchange(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import niswarm.orchestrator.results._publish as publish

    monkeypatch.setattr(publish, "_exchange", lambda a, b: False)
    out = tmp_path / "run"
    for text in ("first", "second"):
        with StagedRun(out) as stage:
            (stage.path / "run.json").write_text(f'{{"status": "{text}"}}')
            stage.publish()
        assert Results(out).status == text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_a_reader_never_mixes_two_runs(tmp_path: Path) -> None:
    from niswarm.orchestrator import RecordingError

    short = {"duration = 40.0": "duration = 1.0", "t_start = 25.0": "t_start = 0.5"}
    exp1, exp2 = (variant(tmp_path, name, replace=short) for name in ("exp1", "exp2"))
    out = tmp_path / "run"
    run_scenario(load_scenario(exp1), out_dir=out, plant=DI)
    reader = Results(out)  # run.json of Exp 1 read; the arrays not yet
    run_scenario(load_scenario(exp2), out_dir=out, plant=DI)
    with pytest.raises(RecordingError, match="replaced by another run"):
        reader.array("y")
    assert len(Results(out).recording.agents) == 6  # opened again: Exp 2, whole
