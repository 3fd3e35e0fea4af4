"""Run robustness (issue 11): one consistent run directory, overflow keeps the status,
a diverging run stops naming the agent and time, SIGTERM handled like Ctrl-C."""

from __future__ import annotations

import json
import signal
import tempfile
from pathlib import Path

import numpy as np
import pytest
from run_helpers import StopAt, sampled, unvalidated_plant, variant

from niswarm.orchestrator import PlantKind, Results, load_scenario, run_scenario
from niswarm.orchestrator.master import FailureCause
from niswarm.orchestrator.results import RunFolderError, write_json

DI = PlantKind.DOUBLE_INTEGRATOR
SHORT = {"duration = 40.0": "duration = 1.0", "t_start = 25.0": "t_start = 0.5"}


def _short(tmp_path: Path, name: str = "exp1", **extra: str) -> Path:
    return variant(tmp_path, name, replace=SHORT | extra, filename=f"{name}-short.toml")


def _strict_json(path: Path) -> dict:
    """json.loads that refuses NaN / Infinity (what other JSON readers do)."""
    def refuse(token: str) -> float:
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(path.read_text(), parse_constant=refuse)


# ---------------------------------------------------------------- item 1: one result set or none
def test_a_new_run_replaces_the_previous_run_directory_as_a_whole(tmp_path: Path) -> None:
    out = tmp_path / "run"
    run_scenario(load_scenario(_short(tmp_path)), out_dir=out, plant=DI)
    (out / "plots").mkdir()
    (out / "plots" / "old.png").write_bytes(b"a plot of the previous run")
    result = run_scenario(load_scenario(_short(tmp_path, "exp2")), out_dir=out, plant=DI)
    assert str(result.status) == "completed"
    assert not (out / "plots").exists()  # it described the previous run
    assert Results(out).recording.agents == ("cf1", "cf2", "cf3", "cf4", "cf5", "cf6")
    assert sorted(p.name for p in out.iterdir()) == ["fmus", "metrics.json", "results.csv",
                                                     "results.npz", "run.json"]
    # the hashes in run.json name the published FMUs, not the staging folder
    assert all(Path(p).parent == out.absolute() / "fmus" for p in Results(out).run["fmus"])
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging left


def test_a_folder_that_is_not_a_run_directory_is_refused_untouched(tmp_path: Path) -> None:
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(RunFolderError, match="no run.json"):
        run_scenario(load_scenario(_short(tmp_path)), out_dir=out, plant=DI)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ---------------------------------------------------------------- item 2: overflow keeps the status
def test_json_writer_turns_non_finite_values_into_null_with_a_reason(tmp_path: Path) -> None:
    write_json(tmp_path / "m.json", {"a": 1.5, "seg": [{"peak": float("inf")}, {"peak": 2.0}],
                                     "agents": {"cf1": {"rms": float("nan"), "low": -float("inf")}}})
    data = _strict_json(tmp_path / "m.json")
    assert data["a"] == 1.5 and data["seg"] == [{"peak": None}, {"peak": 2.0}]
    assert data["agents"]["cf1"] == {"rms": None, "low": None}
    assert data["non_finite"] == {"seg[0].peak": "inf", "agents.cf1.rms": "nan",
                                  "agents.cf1.low": "-inf"}


def test_overflowing_figures_keep_metrics_and_status(tmp_path: Path) -> None:
    # the issue's case: mass = 1e-300 sends positions to ~1e298 (finite) and every error
    # norm overflows; with the bound raised out of the way the run completes
    # (validation refuses that mass, which cannot hover: set after it)
    path = _short(tmp_path, **{"integration_step = 0.001": "integration_step = 0.001\nposition_bound = 1e308"})
    with np.errstate(over="ignore"):
        result = run_scenario(unvalidated_plant(load_scenario(path), mass=1e-300), out_dir=tmp_path / "o")
    y = result.recording.y
    assert np.isfinite(y).all() and np.abs(y).max() > 1e290
    run = _strict_json(tmp_path / "o" / "run.json")
    metrics = _strict_json(tmp_path / "o" / "metrics.json")
    assert run["status"] == str(result.status) == "completed"
    assert run["status_kind"] == "completed" and run["status_cause"] is None
    assert metrics["agents"]["cf1"]["rms_e_norm_m"] is None
    assert metrics["non_finite"]["agents.cf1.rms_e_norm_m"] == "inf"


def test_a_diverging_run_stops_at_the_position_bound_naming_agent_and_time(tmp_path: Path) -> None:
    # h = 0.125 s destabilises Exp 1's sampled-data loop (double integrators): ‖y‖ grows to ~9 m
    path = variant(tmp_path, "exp1", replace={
        "communication_step = 0.01": "communication_step = 0.125\nposition_bound = 5.0"})
    # no ground: the guard is this test's subject (with it, agents crash at z < -1 cm first)
    path.write_text(path.read_text() + "\n[world]\nground = false\n")
    loaded = load_scenario(path, allow_unstable=True)  # the certificate says it diverges
    result = run_scenario(loaded, out_dir=tmp_path / "div", plant=DI, allow_unstable=True)
    # the exact sampled-data solution says which agent first leaves 5 m, and when
    ref = sampled(loaded)
    norms = np.linalg.norm(ref.y, axis=2)
    k = int(np.flatnonzero((norms > 5.0).any(axis=1))[0])
    agent = loaded.scenario.groups[0].agents[int(np.flatnonzero(norms[k] > 5.0)[0])]
    status = Results(tmp_path / "div").status
    assert status == str(result.status)
    assert status.startswith(f"failed: {agent} diverged at t = {ref.t[k]:.6g} s: |y| = ")
    assert "position_bound = 5 m" in status
    # the kind a program reads (not the text): run.json's status_kind and status_cause
    assert result.status.cause is FailureCause.DIVERGED and result.status.diverged
    run = _strict_json(tmp_path / "div" / "run.json")
    assert (run["status_kind"], run["status_cause"]) == ("failed", "diverged")
    assert result.status.steps_completed == k - 1  # points 0 .. k-1 recorded, loadable
    assert result.recording.t.size == k
    np.testing.assert_allclose(result.recording.y, ref.y[:k], atol=1e-6)


# ---------------------------------------------------------------- item 8: SIGTERM like Ctrl-C
def test_sigterm_saves_partial_results_and_leaves_no_temp_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    before = signal.getsignal(signal.SIGTERM)
    result = run_scenario(load_scenario(_short(tmp_path)), out_dir=tmp_path / "term", plant=DI,
                          observers=[StopAt(50, sigterm=True)])
    assert str(result.status) == "interrupted: SIGTERM at t = 0.5 s"
    res = Results(tmp_path / "term")
    assert res.status == str(result.status) and res.metrics["complete"] is False
    assert res.recording.t.size == 51 and res.recording.t[-1] == pytest.approx(0.5, abs=1e-12)
    assert list(scratch.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is before  # the handler is restored
