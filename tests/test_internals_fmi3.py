"""Internals: niswarm's own FMI 3.0 ctypes binding (orchestrator/master/_fmi3.py) behind Slave.

The same life cycle as FMI 2.0 through :class:`Slave`; its one checkpoint reports FMI 3.0
failures with the FMU's log; the library is mapped while an instance lives and unmapped with
the last one; a wrong instantiationToken is refused before anything runs.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from niswarm.fmus import build_fmu
from niswarm.models import double_integrator_model
from niswarm.orchestrator.master import FmuError, FmuUnit, Slave
from niswarm.orchestrator.master import _fmi3 as fmi3

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/maps")


@pytest.fixture(scope="module")
def fmu3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(double_integrator_model(), tmp_path_factory.mktemp("di3"), fmi=3).path


def _mapped(path: Path) -> bool:
    return str(path.resolve()) in Path("/proc/self/maps").read_text()


def _started(unit: FmuUnit, name: str = "di") -> Slave:
    slave = Slave(unit, instance_name=name)
    slave.instantiate()
    slave.setup(start_time=0.0, stop_time=1.0)
    slave.set_reals({"init_pos.x": 2.0})
    slave.enter_initialization()
    slave.exit_initialization()
    return slave


def test_an_fmi3_unit_uses_the_fmi3_binding_and_steps(fmu3: Path, tmp_path: Path) -> None:
    unit = FmuUnit.open(fmu3, workdir=tmp_path)
    assert isinstance(unit.library, fmi3.Fmi3Library)
    assert unit.library.path.parent.name == fmi3.fmi3_platform() == "x86_64-linux"
    slave = _started(unit)
    assert unit.library.loaded and _mapped(unit.library.path)
    pos = slave.block(["pos.x", "vel.x"])
    acc = slave.block(["a_cmd.x"])
    acc.values[:] = [1.0]
    slave.set_block(acc)
    for k in range(10):
        slave.do_step(k * 0.1, 0.1)
    slave.get_block(pos)
    # x(1) = 2 + t^2 / 2 with a = 1 (exact for RK4 on a double integrator, to round-off)
    assert abs(pos.values[0] - 2.5) < 1e-12 and abs(pos.values[1] - 1.0) < 1e-12
    slave.terminate()
    slave.free()
    assert not unit.library.loaded and not _mapped(unit.library.path)


def test_an_fmi3_failure_goes_through_the_checkpoint_with_the_log(fmu3: Path, tmp_path: Path) -> None:
    unit = FmuUnit.open(fmu3, workdir=tmp_path)
    slave = _started(unit)
    slave.do_step(0.0, 0.1)
    with pytest.raises(FmuError, match=r"di: fmi2DoStep failed at t = 0.5 s: status Error; "
                                       r"FMU log: \[Error\] fmi3DoStep: currentCommunicationPoint = 0.5"):
        slave.do_step(0.5, 0.1)
    with pytest.raises(FmuError, match="fmi3DoStep: t \\+ h = 1.1"):  # beyond stopTime
        slave2 = _started(unit, "di2")
        for k in range(11):
            slave2.do_step(k * 0.1, 0.1)
    slave.free()
    slave2.free()
    assert unit.library.users == 0


def test_a_wrong_instantiation_token_is_refused(fmu3: Path, tmp_path: Path) -> None:
    unit = FmuUnit.open(fmu3, workdir=tmp_path)
    object.__setattr__(unit, "model_description", type("MD", (), {"guid": "{wrong}"})())
    slave = Slave(unit, instance_name="bad")
    with pytest.raises(FmuError, match="bad: fmi2Instantiate failed: .*instantiationToken '{wrong}' does not match"):
        slave.instantiate()
    assert unit.library.users == 0 and not unit.library.loaded


def test_the_shim_gets_and_sets_array_elements_in_one_call(tmp_path: Path) -> None:
    """Once a port is an array element, a get or a set is still one FMI 3.0 call (it was one
    per value): the scalars asked for and each array touched, whole, with each value where the
    value-by-value calls put it (the plant's exact update: x = x0 + v0 h + a h²/2)."""
    import ctypes

    from fmi3_array_fmus import build_array_plant

    unit = FmuUnit.open(build_array_plant(tmp_path / "plant"), workdir=tmp_path / "work")
    slave = Slave(unit, instance_name="arrays")
    slave.instantiate()
    slave.setup(start_time=0.0, stop_time=1.0)
    slave.set_reals({"start[0]": 1.0, "start[4]": 2.0, "gain": 0.5})
    slave.enter_initialization()
    slave.exit_initialization()
    calls = ctypes.CDLL(str(unit.library.path)).arrayplant_calls
    counts = (ctypes.c_ulong * 2)()

    def counted() -> tuple[int, int]:
        calls(ctypes.byref(counts, 0), ctypes.byref(counts, ctypes.sizeof(ctypes.c_ulong)))
        return counts[0], counts[1]

    acc = slave.block(["accel[2]", "gain", "accel[0]"])
    out = slave.block(["state[1][1]", "position[0]", "gain", "state[0][1]", "position[1]"])
    acc.values[:] = [4.0, 1.0, 2.0]
    before = counted()
    slave.set_block(acc)
    assert counted() == (before[0], before[1] + 1)
    slave.do_step(0.0, 0.5)
    slave.get_block(out)
    assert counted() == (before[0] + 1, before[1] + 1)
    # vel.y = 2 (a_y = 0); pos.x = 1 + 0 + 2 * 0.125; pos.y = 0 + 2 * 0.5
    assert list(out.values) == [2.0, 1.25, 1.0, 1.0, 1.0]
    slave.terminate()
    slave.free()
