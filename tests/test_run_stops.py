"""Every kind of stop saves points 0 .. steps_completed (issue 19 item 8): run.json's
``steps_completed`` and the time in the status name the last saved point, on the Python
path and on both C paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from run_helpers import StopAt, unvalidated_plant, variant

from niswarm.orchestrator import LoopPath, PlantKind, Results, load_scenario, run_scenario

DI = PlantKind.DOUBLE_INTEGRATOR
STOP = 57


def _short(tmp_path: Path, **extra: str) -> Path:
    return variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 2.0", **extra})


def _check(result: object, out: Path) -> None:
    run = Results(out).run
    n = result.recording.t.size
    assert run["steps_completed"] == result.status.steps_completed == n - 1
    t_last = float(result.recording.t[-1])
    assert np.isclose(t_last, result.recording.t[0] + run["steps_completed"] * 0.01, rtol=0, atol=1e-12)


@pytest.mark.parametrize("how", ["sigint", "sigterm"])
@pytest.mark.parametrize("loop", [LoopPath.PYTHON, LoopPath.C_POINT, LoopPath.C_BLOCK])
def test_an_interrupted_run_saves_the_points_it_names(tmp_path: Path, how: str, loop: LoopPath) -> None:
    stop = StopAt(STOP, sigterm=how == "sigterm", blocks=loop is LoopPath.C_BLOCK)
    result = run_scenario(load_scenario(_short(tmp_path)), out_dir=tmp_path / "o", plant=DI,
                          loop=None if loop is LoopPath.C_BLOCK else loop, observers=[stop])
    assert result.status.kind.value == "interrupted"
    assert result.run_info["loop_path"] == loop.value
    _check(result, tmp_path / "o")
    t_last = float(result.recording.t[-1])
    assert f"at t = {t_last:.6g} s" in str(result.status)
    if loop is not LoopPath.C_BLOCK:  # per point: the stop comes at point STOP's observers,
        assert result.status.steps_completed == STOP  # after the recorder has it


@pytest.mark.parametrize("loop", [LoopPath.PYTHON, None])
def test_a_diverged_run_saves_the_points_before_it(tmp_path: Path, loop: LoopPath | None) -> None:
    path = _short(tmp_path, **{"communication_step = 0.01": "communication_step = 0.01\nposition_bound = 1.2"})
    result = run_scenario(load_scenario(path), out_dir=tmp_path / "o", plant=DI, loop=loop)
    assert str(result.status).startswith("failed: ") and "diverged at t = " in str(result.status)
    _check(result, tmp_path / "o")
    # the status names the point that broke the bound: the one after the last saved
    t_fail = float(str(result.status).split("diverged at t = ")[1].split(" s")[0])
    assert np.isclose(t_fail, float(result.recording.t[-1]) + 0.01, atol=1e-6)


@pytest.mark.parametrize("loop", [LoopPath.PYTHON, None])
def test_a_nan_plant_saves_the_points_before_it(tmp_path: Path, loop: LoopPath | None) -> None:
    # a mass of 1e-320 (denormal) makes the double integrator's acceleration overflow to inf
    # (validation refuses that mass, which cannot hover: set after it)
    result = run_scenario(unvalidated_plant(load_scenario(_short(tmp_path)), mass=1e-300),
                          out_dir=tmp_path / "o", loop=loop)
    assert str(result.status).startswith("failed: ")
    _check(result, tmp_path / "o")
