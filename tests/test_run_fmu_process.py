"""Out-of-process FMUs (issue 11.3): a crashing, exiting or hanging third-party FMU ends the
run with a failed status naming the instance and the time, and the results so far."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hostile_fmus import Fault, build_hostile_fmu, hostile_plant_scenario
from run_helpers import sampled

from niswarm.orchestrator import Results, RunStatus, StartEvent, StepEvent, load_scenario, run_scenario
from niswarm.orchestrator.cli import main


@pytest.fixture(scope="module")
def hostile(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_hostile_fmu(tmp_path_factory.mktemp("hostile"))


def test_out_of_process_is_bit_identical_to_in_process(tmp_path: Path, hostile: Path) -> None:
    runs = {}
    for process in ("in", "out"):
        path = hostile_plant_scenario(tmp_path, hostile, fault=Fault.NONE, process=process,
                                      name=f"well-{process}")
        runs[process] = run_scenario(load_scenario(path), out_dir=tmp_path / process)
        assert str(runs[process].status) == "completed"
    assert runs["in"].run_info["batched_fmi_calls"] is True    # the C loop
    assert runs["out"].run_info["batched_fmi_calls"] is False  # the Python reference path
    a, b = (np.load(tmp_path / p / "results.npz") for p in ("in", "out"))
    assert sorted(a.files) == sorted(b.files)
    for key in a.files:
        assert np.array_equal(a[key], b[key]), key  # bitwise
    # and both are right: the hostile plant is an exact zero-order-hold double integrator,
    # so the loop is the exact sampled-data solution (to the controller FMU's round-off)
    ref = sampled(load_scenario(tmp_path / "well-out.toml"))
    np.testing.assert_allclose(a["y"], ref.y, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("fault", "how"), [
    (Fault.SEGFAULT, "crashed (signal 11)"),
    (Fault.ABORT, "crashed (signal 6)"),
    (Fault.EXIT0, "crashed (exit code 0)"),
    (Fault.HANG, "hung (no answer within 1 s)"),
], ids=["segfault", "abort", "exit0", "hang"])
def test_a_dying_or_hanging_fmu_fails_the_run_and_keeps_the_results(
        tmp_path: Path, hostile: Path, fault: Fault, how: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    path = hostile_plant_scenario(tmp_path, hostile, fault=fault, fault_time=0.5, call_timeout=1.0)
    out = tmp_path / "out"
    # the command's exit code says failure, even for an FMU that called exit(0)
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 1
    assert f"cf1.plant {how} at t = 0.5 s in fmi2DoStep" in capsys.readouterr().err
    res = Results(out)
    assert res.status.startswith(f"failed: cf1.plant {how} at t = 0.5 s in fmi2DoStep")
    # points k = 0 .. 50 were exchanged and recorded before the step from t = 0.5 s
    rec = res.recording
    assert rec.t.size == 51 and rec.t[-1] == pytest.approx(0.5, abs=1e-12)
    assert np.isfinite(rec.y).all() and res.metrics["complete"] is False
    assert res.run["steps_completed"] == 50


class _InterruptSoon:
    """At point ``k`` (just before the plant's doStep hangs), Ctrl-C in ``delay`` s."""

    def __init__(self, k: int, delay: float) -> None:
        self.k, self.delay = k, delay

    def on_start(self, event: StartEvent) -> None: ...

    def on_step(self, event: StepEvent) -> None:
        if event.k == self.k:
            threading.Timer(self.delay, os.kill, (os.getpid(), signal.SIGINT)).start()

    def on_end(self, status: RunStatus) -> None: ...


def test_ctrl_c_stops_a_hanging_out_of_process_fmu(tmp_path: Path, hostile: Path) -> None:
    path = hostile_plant_scenario(tmp_path, hostile, fault=Fault.HANG, fault_time=0.5,
                                  call_timeout=600.0)
    t0 = time.monotonic()
    result = run_scenario(load_scenario(path), out_dir=tmp_path / "int",
                          observers=[_InterruptSoon(50, 0.5)])
    assert time.monotonic() - t0 < 120.0  # not the 600 s timeout
    assert str(result.status) == "interrupted: by the user at t = 0.5 s"
    assert Results(tmp_path / "int").recording.t.size == 51
