"""The adapter's batched FMI calls: same numbers as per-instance calls; errors name the instance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.fmus import build_fmu
from niswarm.models import double_integrator_model
from niswarm.orchestrator import PlantKind, load_scenario, run_scenario
from niswarm.orchestrator.master import FmuError, FmuUnit, Slave
from niswarm.orchestrator.master.native import BatchLibrary, RealBatch, RealCall, StepBatch


def test_python_fallback_gives_bit_identical_results(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    loaded = load_scenario(SCENARIOS / "exp2.toml")
    compiled = run_scenario(loaded, out_dir=tmp_path / "c", plant=PlantKind.DOUBLE_INTEGRATOR, progress=False)
    monkeypatch.setattr(BatchLibrary, "load", classmethod(lambda cls: cls(None, None)))
    fallback = run_scenario(loaded, out_dir=tmp_path / "py", plant=PlantKind.DOUBLE_INTEGRATOR, progress=False)
    a, b = np.load(compiled.out_dir / "results.npz"), np.load(fallback.out_dir / "results.npz")
    for key in a.files:
        assert np.array_equal(a[key], b[key]), key


@pytest.fixture()
def slaves(tmp_path: Path) -> list[Slave]:
    unit = FmuUnit.open(build_fmu(double_integrator_model(), tmp_path).path, workdir=tmp_path / "x")
    out = []
    for i in range(3):
        s = Slave(unit, instance_name=f"cf{i + 1}.plant")
        s.instantiate()
        s.setup(start_time=0.0)
        s.set_reals({"init_pos.x": float(i)})
        s.enter_initialization()
        s.exit_initialization()
        out.append(s)
    yield out
    for s in out:
        s.free()


def test_batched_get_set_step_match_the_double_integrator(tmp_path: Path, slaves: list[Slave]) -> None:
    lib = BatchLibrary.load()
    assert lib.compiled
    pos = RealBatch(lib, RealCall.GET, slaves, [s.block(["pos.x", "pos.y", "pos.z"]) for s in slaves])
    acc = RealBatch(lib, RealCall.SET, slaves, [s.block(["a_cmd.x", "a_cmd.y", "a_cmd.z"]) for s in slaves])
    step = StepBatch(lib, slaves)
    acc.values[:] = [[1.0, 0, 0], [0, 2.0, 0], [0, 0, -1.0]]
    acc()
    for k in range(10):
        step(k * 0.1, 0.1)
    pos()
    # p(1 s) = p0 + a t^2 / 2 exactly for a double integrator under constant input
    np.testing.assert_allclose(pos.values, [[0.5, 0, 0], [1.0, 1.0, 0], [2.0, 0, -0.5]], atol=1e-12)


def test_a_failing_instance_is_named(tmp_path: Path, slaves: list[Slave]) -> None:
    lib = BatchLibrary.load()
    acc = RealBatch(lib, RealCall.SET, slaves, [s.block(["a_cmd.x", "a_cmd.y", "a_cmd.z"]) for s in slaves])
    acc.values[1, 0] = np.nan  # the FMU rejects non-finite inputs with fmi2Error
    with pytest.raises(FmuError, match=r"cf2\.plant: fmi2SetReal failed"):
        acc()
