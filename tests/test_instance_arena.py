"""The instance arena (master/_arena.py, c/niswarm_arena.c): blocks placed one after the
other in the order made, aligned and zeroed, calloc outside the window, every block freed
through the same callback; only niswarm's own FMUs get it; runs bit-identical with and
without it."""

from __future__ import annotations

import ctypes
import tomllib
from pathlib import Path

import numpy as np
import pytest

from niswarm.fmus import build_fmu, plant_request
from niswarm.models import PlantKind
from niswarm.orchestrator import loads_scenario, run_scenario
from niswarm.orchestrator.master import Execution, FmuChoice, FmuUnit, SlaveFactory
from niswarm.orchestrator.master.native import BatchLibrary, InstanceArena, huge_pages_available
from niswarm.orchestrator.scenario import FmuProcess

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def lib() -> BatchLibrary:
    library = BatchLibrary.load()
    if not library.compiled:
        pytest.skip("no C compiler: no batch library")
    return library


def _callbacks(arena: InstanceArena) -> tuple[ctypes._CFuncPtr, ctypes._CFuncPtr]:
    alloc = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_size_t, ctypes.c_size_t)(arena.allocate_address)
    free = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(arena.free_address)
    return alloc, free


def test_blocks_follow_each_other_aligned_and_zeroed(lib: BatchLibrary) -> None:
    arena = lib.instance_arena(huge=False)
    alloc, free = _callbacks(arena)
    sizes = [2240, 1, 100, 4096, 63]
    with arena.window():
        blocks = [alloc(1, s) for s in sizes]
    for p, s in zip(blocks, sizes):
        assert p % 64 == 0
        assert bytes((ctypes.c_char * s).from_address(p)) == bytes(s)  # zeroed
    # each after the previous: its end, plus the 16-byte header, rounded up to 64 bytes
    for (p, s), q in zip(zip(blocks, sizes), blocks[1:]):
        assert q == (p + s + 16 + 63) // 64 * 64
    assert arena.bytes == sum(sizes)
    outside = alloc(3, 8)  # no window: calloc, not in the arena
    assert not blocks[0] <= outside < blocks[-1] + 64
    assert bytes((ctypes.c_char * 24).from_address(outside)) == bytes(24)
    assert arena.bytes == sum(sizes)
    free(outside)
    arena.release()
    for p in blocks:  # the memory stays until the last block is freed
        ctypes.memset(p, 1, 1)
        free(p)
    assert not arena.open
    with pytest.raises(RuntimeError, match="released"):
        with arena.window():
            pass


def test_a_block_larger_than_a_chunk_gets_its_own(lib: BatchLibrary) -> None:
    arena = lib.instance_arena(huge=False)
    alloc, free = _callbacks(arena)
    with arena.window():
        small, big, after = alloc(1, 64), alloc(1, 20 << 20), alloc(1, 64)
    ctypes.memset(big, 7, 20 << 20)
    assert small and big and after and arena.bytes == 128 + (20 << 20)
    for p in (small, big, after):
        free(p)
    arena.release()


@pytest.mark.parametrize(("text", "available"), [("always [madvise] never\n", True),
                                                  ("[always] madvise never\n", True),
                                                  ("always madvise [never]\n", False)])
def test_huge_pages_follow_the_kernels_mode(tmp_path: Path, text: str, available: bool) -> None:
    (tmp_path / "enabled").write_text(text)
    assert huge_pages_available(tmp_path / "enabled") is available
    assert huge_pages_available(tmp_path / "missing") is False


def test_only_niswarms_own_fmus_get_the_arena(tmp_path: Path, lib: BatchLibrary) -> None:
    built = build_fmu(plant_request(PlantKind.DOUBLE_INTEGRATOR).model, tmp_path / "fmu")
    unit = FmuUnit.open(built.path, workdir=tmp_path / "work")
    factory, arena = SlaveFactory(tmp_path / "work"), lib.instance_arena(huge=False)
    ours = factory.make(unit, FmuChoice(built.path, {}, {}, arena=True), "a.plant", memory=arena)
    theirs = factory.make(unit, FmuChoice(built.path, {}, {}, FmuProcess.IN), "b.plant", memory=arena)
    for slave in (ours, theirs):
        slave.instantiate()
    placed = arena.bytes
    assert placed > 0 and ours.component_address % 64 == 0
    theirs.free()
    assert arena.bytes == placed  # the third party's came from libc
    ours.free()
    arena.release()


def _exp1(duration: float) -> dict:
    table = tomllib.loads((ROOT / "scenarios" / "exp1.toml").read_text())
    table["simulation"]["duration"] = duration
    return table


def test_runs_are_bit_identical_with_and_without_the_arena(monkeypatch: pytest.MonkeyPatch) -> None:
    loaded = loads_scenario(_exp1(0.1), base_dir=ROOT / "scenarios", file="exp1.toml")
    used: list[tuple[int, bool] | None] = []
    instantiate = Execution.instantiate

    def spy(self: Execution) -> None:
        instantiate(self)
        used.append(self.instance_memory)

    monkeypatch.setattr(Execution, "instantiate", spy)
    with_arena = run_scenario(loaded)
    monkeypatch.setattr(BatchLibrary, "instance_arena", lambda self: None)
    without = run_scenario(loaded)
    assert used[0] is not None and used[0][0] > 0 and used[1] is None
    assert with_arena.completed and without.completed
    for name in ("y", "xi", "u"):
        assert np.array_equal(getattr(with_arena.recording, name), getattr(without.recording, name))
