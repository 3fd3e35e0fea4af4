"""Internals: port blocks are resolved once per FMU unit and name list (issue 22 item 1).

Every instance of a unit that asks for the same FMU names shares one value-reference array
(FMI only reads it), so set-up of N agents resolves a handful of lists, not a few per
instance; an unknown name is still refused on every call, and a mapped port resolves to
its own list.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from niswarm.fmus import build_fmu, plant_request
from niswarm.models import PlantKind
from niswarm.orchestrator.master import FmuError, FmuUnit, Slave

_U = ["a_cmd.x", "a_cmd.y", "a_cmd.z"]
_Y = ["pos.x", "pos.y", "pos.z"]


def _started(unit: FmuUnit, name: str, ports: dict[str, str] | None = None) -> Slave:
    slave = Slave(unit, instance_name=name, ports=ports)
    slave.instantiate()
    slave.setup(start_time=0.0, stop_time=1.0)
    slave.enter_initialization()
    slave.exit_initialization()
    return slave


def test_blocks_share_one_resolution_per_unit_and_name_list(tmp_path: Path) -> None:
    built = build_fmu(plant_request(PlantKind.DOUBLE_INTEGRATOR).model, tmp_path / "fmu")
    unit = FmuUnit.open(built.path, workdir=tmp_path / "work")
    slaves = [_started(unit, f"di{i}") for i in range(5)]
    # "pos.x" read through a mapped port name: the FMU names (not the ports) are the key
    mapped = _started(unit, "mapped", ports={"where.x": "pos.x", "where.y": "pos.y", "where.z": "pos.z"})
    blocks_u = [s.block(_U) for s in slaves]
    blocks_y = [s.block(_Y) for s in slaves] + [mapped.block(["where.x", "where.y", "where.z"])]
    assert len({id(b._vr) for b in blocks_u}) == 1 and len({id(b._vr) for b in blocks_y}) == 1
    assert list(blocks_u[0]._vr) == unit.references(_U).tolist()
    assert list(blocks_y[-1]._vr) == unit.references(_Y).tolist()
    assert blocks_y[-1].names == ("where.x", "where.y", "where.z")
    # two name lists and the resources URI, whatever the number of instances
    assert sorted(map(str, unit._resolved)) == sorted(map(str, [tuple(_U), tuple(_Y), "resources"]))
    # buffers stay per block: each instance steps with its own input, x = u t^2 / 2
    for i, (slave, block) in enumerate(zip(slaves, blocks_u)):
        block.values[:] = [1.0 + i, -2.0, 0.5]
        slave.set_block(block)
    for slave in slaves:
        for k in range(10):
            slave.do_step(k * 0.01, 0.01)
    for i, (slave, block) in enumerate(zip(slaves, blocks_y)):
        slave.get_block(block)
        np.testing.assert_allclose(block.values, 0.5 * np.array([1.0 + i, -2.0, 0.5]) * 0.1**2,
                                   rtol=0, atol=1e-12)
    with pytest.raises(FmuError, match=r"no variable for port\(s\) 'pos\.w'"):
        slaves[0].block(["pos.x", "pos.w"])
    with pytest.raises(FmuError, match=r"'where\.w' \(mapped to 'pos\.w'\)"):
        Slave(unit, instance_name="m2", ports={"where.w": "pos.w"}).block(["where.w"])
    assert len(unit._resolved) == 3  # a refused list is not stored
    for slave in (*slaves, mapped):
        slave.terminate()
        slave.free()
