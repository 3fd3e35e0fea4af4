"""Slave and ProxySlave implement one protocol (SlaveProtocol, issue 18 item 8): the same
members with the same signatures, `in_process` set by both, and `callable_from_c` reading it.
Real instances of both step one FMU and give the same outputs."""

from __future__ import annotations

import inspect
from pathlib import Path

import numpy as np
import pytest

from niswarm.fmus import build_fmu, plant_request
from niswarm.models import PlantKind
from niswarm.orchestrator.master import FmuChoice, FmuUnit, ProxySlave, Slave, SlaveFactory, SlaveProtocol
from niswarm.orchestrator.master.native import callable_from_c
from niswarm.orchestrator.scenario import FmuProcess

MEMBERS = sorted(n for n in dir(SlaveProtocol) if not n.startswith("_")) + ["name", "time", "unit"]


def test_the_protocol_names_the_whole_interface() -> None:
    assert {"in_process", "do_step", "set_block", "get_block", "function_address", "free"} <= set(MEMBERS)


@pytest.mark.parametrize("cls", [Slave, ProxySlave])
@pytest.mark.parametrize("member", sorted(set(MEMBERS) - {"name", "time", "unit"}))
def test_both_slaves_have_every_member_with_its_signature(cls: type, member: str) -> None:
    want, got = getattr(SlaveProtocol, member), getattr(cls, member)
    if isinstance(want, property):
        assert isinstance(got, property), f"{cls.__name__}.{member} must be a property"
        return
    assert inspect.signature(got) == inspect.signature(want), f"{cls.__name__}.{member}"


def _step(slave: SlaveProtocol, factory: SlaveFactory) -> np.ndarray:
    slave.instantiate()
    slave.setup(start_time=0.0, stop_time=1.0)
    slave.enter_initialization()
    slave.exit_initialization()
    u, y = slave.block(["a_cmd.x", "a_cmd.y", "a_cmd.z"]), slave.block(["pos.x", "pos.y", "pos.z"])
    u.values[:] = [1.0, -2.0, 0.5]
    slave.set_block(u)
    for k in range(10):
        slave.do_step(k * 0.01, 0.01)
    if isinstance(slave, ProxySlave):
        factory.flush()  # a proxy posts its steps; the execution waits for them at once
    slave.get_block(y)
    slave.terminate()
    slave.free()
    return y.values.copy()


def test_real_instances_say_where_they_run_and_agree(tmp_path: Path) -> None:
    built = build_fmu(plant_request(PlantKind.DOUBLE_INTEGRATOR).model, tmp_path / "fmu")
    unit = FmuUnit.open(built.path, workdir=tmp_path / "work")
    factory = SlaveFactory(tmp_path / "work")
    inside = factory.make(unit, FmuChoice(built.path, {}, {}, FmuProcess.IN), "di.in")
    outside = factory.make(unit, FmuChoice(built.path, {}, {}, FmuProcess.OUT), "di.out")
    assert type(inside) is Slave and type(outside) is ProxySlave
    for slave, expected in ((inside, True), (outside, False)):
        assert slave.in_process is expected and callable_from_c(slave) is expected
    y_in, y_out = _step(inside, factory), _step(outside, factory)
    # x(t) = u t^2 / 2 from rest, t = 0.1 s, exact for the discretised double integrator
    np.testing.assert_allclose(y_in, 0.5 * np.array([1.0, -2.0, 0.5]) * 0.1**2, rtol=0, atol=1e-12)
    assert np.array_equal(y_in, y_out)


def test_workers_reuse_the_unit_cache_extraction(tmp_path: Path) -> None:
    """Two runs (two factories, each with its own work folder, as two cases of a sweep task)
    share an FmuUnitCache: their out-of-process workers open the FMU where the cache
    extracted it, so the FMU is extracted once in all (before: once more per run, by the
    worker, into the run's folder) and every run's results are the same."""
    from niswarm.orchestrator.master import FmuUnitCache

    built = build_fmu(plant_request(PlantKind.DOUBLE_INTEGRATOR).model, tmp_path / "fmu")
    cache = FmuUnitCache(tmp_path / "units")
    outputs = []
    for run in ("run1", "run2"):
        unit = cache.open(built.path)
        factory = SlaveFactory(tmp_path / run)
        slave = factory.make(unit, FmuChoice(built.path, {}, {}, FmuProcess.OUT), f"di.{run}")
        outputs.append(_step(slave, factory))
        factory.close()
    extractions = sorted(p.parent.relative_to(tmp_path) for p in tmp_path.rglob("modelDescription.xml"))
    assert len(cache) == 1
    assert [str(p) for p in extractions] == [str(cache.open(built.path).unzip_dir.relative_to(tmp_path))]
    assert not (tmp_path / "run1").exists() and not (tmp_path / "run2").exists()
    assert np.array_equal(outputs[0], outputs[1])
