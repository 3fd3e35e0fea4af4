"""The per-user FMU build cache: a second build compiles nothing; any change rebuilds;
concurrent builders end with one valid FMU.  Every test uses its own cache folder and
counts real compiler invocations through a logging ``CC`` wrapper."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from run_helpers import SCENARIOS

from niswarm.fmus import CACHE_ENV, NO_CACHE_ENV, build_fmu, cache_dir
from niswarm.models import controller_model, double_integrator_model
from niswarm.orchestrator import PlantKind, load_scenario, run_scenario


@pytest.fixture()
def compiler_log(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh cache folder and a ``CC`` that appends one line per compiler call to the log."""
    log = tmp_path / "cc.log"
    wrapper = tmp_path / "cc.sh"
    gcc = shutil.which("gcc")
    assert gcc is not None
    wrapper.write_text(f'#!/bin/sh\necho call >> "{log}"\nexec "{gcc}" "$@"\n')
    wrapper.chmod(0o755)
    monkeypatch.setenv("CC", str(wrapper))
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.delenv(NO_CACHE_ENV, raising=False)
    return log


def _calls(log: Path) -> int:
    return len(log.read_text().splitlines()) if log.exists() else 0


def test_cache_location_follows_the_environment(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "c"))
    assert cache_dir("fmus") == tmp_path / "c" / "fmus"
    monkeypatch.delenv(CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir("fmus") == tmp_path / "xdg" / "niswarm" / "fmus"
    monkeypatch.setenv(NO_CACHE_ENV, "1")
    assert cache_dir("fmus") is None


def test_a_second_run_of_a_scenario_compiles_nothing(compiler_log: Path, tmp_path: Path) -> None:
    loaded = load_scenario(SCENARIOS / "exp2.toml")
    first = run_scenario(loaded, out_dir=tmp_path / "a", plant=PlantKind.DOUBLE_INTEGRATOR)
    built = _calls(compiler_log)
    assert built == 3  # the controller, the double-integrator plant and the batch library
    second = run_scenario(loaded, out_dir=tmp_path / "b", plant=PlantKind.DOUBLE_INTEGRATOR)
    assert _calls(compiler_log) == built  # a new run folder, no compiler call
    assert first.run_info["fmus"].values() and \
        sorted(first.run_info["fmus"].values()) == sorted(second.run_info["fmus"].values())
    a, b = np.load(first.out_dir / "results.npz"), np.load(second.out_dir / "results.npz")
    assert all(np.array_equal(a[k], b[k]) for k in a.files)


def test_a_changed_parameter_default_or_source_rebuilds(compiler_log: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    first = build_fmu(double_integrator_model(), tmp_path / "a")
    assert _calls(compiler_log) == 1
    build_fmu(double_integrator_model(), tmp_path / "b")
    assert _calls(compiler_log) == 1  # cached
    # another default of the integration-step parameter: another model description
    step = build_fmu(double_integrator_model(), tmp_path / "c", integration_step=2e-3)
    assert _calls(compiler_log) == 2 and step.sha256 != first.sha256
    # another parameter default (the controller's sigma) and another model source (a
    # renamed model: other generated C, other GUID)
    build_fmu(controller_model([[-10.0]], [1.0], [9.0], -1.0, sigma=1.0), tmp_path / "d")
    build_fmu(controller_model([[-10.0]], [1.0], [9.0], -1.0, sigma=2.0), tmp_path / "d")
    build_fmu(dataclasses.replace(double_integrator_model(), name="double_integrator_b"),
              tmp_path / "d")
    assert _calls(compiler_log) == 5
    # other compiler flags (the CC command is part of the key)
    monkeypatch.setenv("CC", f"{compiler_log.with_name('cc.sh')} -O3")
    build_fmu(double_integrator_model(), tmp_path / "e")
    assert _calls(compiler_log) == 6
    # rebuild=True always compiles, and the same compiler gives the same bytes
    monkeypatch.setenv("CC", str(compiler_log.with_name("cc.sh")))
    forced = build_fmu(double_integrator_model(), tmp_path / "a", rebuild=True)
    assert _calls(compiler_log) == 7 and forced.sha256 == first.sha256


def test_without_the_cache_every_new_folder_compiles(compiler_log: Path, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(NO_CACHE_ENV, "1")
    build_fmu(double_integrator_model(), tmp_path / "a")
    build_fmu(double_integrator_model(), tmp_path / "a")  # same folder: reused (same GUID)
    build_fmu(double_integrator_model(), tmp_path / "b")
    assert _calls(compiler_log) == 2
    assert not (tmp_path / "cache").exists()


_BUILD = """
import sys
from pathlib import Path
from niswarm.fmus import build_fmu
from niswarm.models import quadcopter_model
print(build_fmu(quadcopter_model(), Path(sys.argv[1])).sha256)
"""


def test_two_processes_building_the_same_fmu_end_with_one_valid_fmu(compiler_log: Path,
                                                                    tmp_path: Path) -> None:
    out = tmp_path / "shared"
    procs = [subprocess.Popen([sys.executable, "-c", _BUILD, str(out)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    assert all(p.returncode == 0 for p in procs), [r[1] for r in results]
    shas = {r[0].strip() for r in results}
    assert len(shas) == 1  # both report the same bytes
    entries = [p for p in (tmp_path / "cache").rglob("*") if p.is_file()]
    assert [p.name for p in entries] == ["quadcopter.fmu"]  # one entry, no temporary left
    assert sorted(p.name for p in out.iterdir()) == ["quadcopter.fmu"]
    assert entries[0].read_bytes() == (out / "quadcopter.fmu").read_bytes()
    md = read_model_description(str(out / "quadcopter.fmu"))
    assert md.coSimulation.modelIdentifier == "quadcopter"
    # it runs: hovering at the default start (the origin) under a zero command for 0.1 s
    res = simulate_fmu(str(out / "quadcopter.fmu"), stop_time=0.1, output_interval=0.01,
                       output=["pos.z"])
    assert abs(res["pos.z"][-1]) < 1e-6


def _batch_mappings() -> int:
    return sum("libniswarm_batch" in line for line in Path("/proc/self/maps").read_text().splitlines())


def test_the_batch_library_is_compiled_once_and_mapped_once(compiler_log: Path, tmp_path: Path) -> None:
    """Issue 11 item 9: runs in one process no longer each compile and map the library."""
    loaded = load_scenario(SCENARIOS / "exp2.toml")
    short = loaded.scenario.model_copy(update={"simulation": loaded.scenario.simulation.model_copy(
        update={"duration": 0.1})})
    run_scenario(short, plant=PlantKind.DOUBLE_INTEGRATOR)
    calls, maps = _calls(compiler_log), _batch_mappings()
    assert calls == 3 and maps > 0
    for _ in range(5):
        result = run_scenario(short, plant=PlantKind.DOUBLE_INTEGRATOR)
        assert result.completed and result.run_info["batched_fmi_calls"]
    assert _calls(compiler_log) == calls and _batch_mappings() == maps
    # another process with the same cache compiles nothing either (once per install)
    code = ("from niswarm.orchestrator.master.native import BatchLibrary; "
            "assert BatchLibrary.load().compiled")
    subprocess.run([sys.executable, "-c", code], check=True)
    assert _calls(compiler_log) == calls
