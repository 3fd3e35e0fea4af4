"""The code-generation options (CSE, hoisted ODE invariants, inline fmin/fmax) change the
C code but not one bit of the results: every option on and every option off give the same
trajectory of the quadcopter FMU, also across fmi2GetFMUstate / fmi2SetFMUstate; the
inline fmin/fmax follow C99's NaN rule."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmu_helpers import Instance, Unit

from niswarm.fmus import CodegenOptions, build_fmu
from niswarm.models import StaticModel, Variable, quadcopter_model

ALL_OFF = CodegenOptions(cse=False, hoist_invariants=False, inline_min_max=False)
VARIANTS = {
    "default": CodegenOptions(),
    "cse": CodegenOptions(cse=True, hoist_invariants=False, inline_min_max=False),
    "hoist": CodegenOptions(cse=False, hoist_invariants=True, inline_min_max=False),
    "min-max": CodegenOptions(cse=False, hoist_invariants=False, inline_min_max=True),
    "off": ALL_OFF,
}


@pytest.fixture(scope="module")
def quads(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Unit]:
    out = tmp_path_factory.mktemp("quad_variants")
    model = quadcopter_model()
    return {name: Unit(build_fmu(model, out / name, codegen=options, cache=False).path,
                       out / name / "x")
            for name, options in VARIANTS.items()}


def _inputs(k: int) -> dict[str, float]:
    """Commands that exercise the inner loop's limits (tilt, thrust) and the drag."""
    return {"a_cmd.x": 6.0 * math.sin(0.05 * k), "a_cmd.y": 4.0 * math.cos(0.031 * k),
            "a_cmd.z": 3.0 * math.sin(0.017 * k) - 1.0, "yaw_cmd": 0.8 * math.sin(0.02 * k),
            "wind.x": 1.5, "wind.y": -0.5 * math.cos(0.01 * k), "wind.z": 0.2}


def _trajectory(unit: Unit, *, h: float, steps: int, commanded: bool = True) -> np.ndarray:
    """Every output after each step (h not a multiple of the 1 ms sub-step: the last
    sub-step is shortened); halfway, 20 steps are taken, undone with fmi2SetFMUstate and
    taken again."""
    inst = Instance(unit, "q")
    wanted = {"init_pos.x": 0.3, "init_yaw": 0.4, "drag_xy": 0.02, "drag_z": 0.03}
    inst.start({k: v for k, v in wanted.items() if k in unit.vr})
    outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
    rows = []
    k = 0
    state = None
    while k < steps:
        if k == steps // 2 and state is None:
            state = inst.slave.getFMUstate()
            for j in range(20):
                inst.set({n: v for n, v in _inputs(10_000 + j).items() if n in unit.vr})
                inst.slave.doStep((k + j) * h, h)
            inst.slave.setFMUstate(state)
        inst.set({n: v for n, v in _inputs(k).items() if n in unit.vr} if commanded else {})
        inst.slave.doStep(k * h, h)
        rows.append(inst.get(outputs))
        k += 1
    inst.slave.freeFMUstate(state)
    inst.free()
    return np.array(rows)


@pytest.mark.parametrize("name", [n for n in VARIANTS if n != "off"])
def test_every_option_gives_the_bits_of_every_option_off(quads: dict[str, Unit], name: str) -> None:
    ref = _trajectory(quads["off"], h=0.0105, steps=240)
    got = _trajectory(quads[name], h=0.0105, steps=240)
    assert np.array_equal(ref, got)  # bit for bit
    # the commands act (the comparison could fail): the vehicle moves and turns
    still = _trajectory(quads["off"], h=0.0105, steps=240, commanded=False)
    assert np.abs(ref[:, 0:3] - still[:, 0:3]).max() > 0.1
    assert np.abs(ref[:, 6:10] - still[:, 6:10]).max() > 0.01


def _sources(unit: Unit) -> str:
    with zipfile.ZipFile(unit.fmu) as z:
        return z.read("sources/quadcopter_casadi.c").decode() + z.read(
            "sources/quadcopter_model.c").decode()


def test_the_default_build_hoists_invariants_and_inlines_min_max(quads: dict[str, Unit]) -> None:
    default, off = _sources(quads["default"]), _sources(quads["off"])
    assert "quadcopter_ode_invariants" in default and "return fmin(x, y);" not in default
    assert "quadcopter_ode_invariants" not in off and "return fmin(x, y);" in off
    # the model table's last entry: how many invariants the ODE takes (> 0 when hoisted)
    tail = default.rsplit("{quadcopter_ode_invariants, quadcopter_ode_invariants_work},", 1)[1]
    assert int(tail.split("}")[0]) > 0


def _min_max_model() -> StaticModel:
    t, u, p = ca.SX.sym("t"), ca.SX.sym("u", 2), ca.SX.sym("p", 0)
    nan_or_root = ca.sqrt(u[0])  # NaN for u0 < 0: the NaN argument of fmin / fmax
    y = ca.vertcat(ca.fmin(nan_or_root, u[1]), ca.fmin(u[1], nan_or_root),
                   ca.fmax(nan_or_root, u[1]), ca.fmax(u[1], nan_or_root),
                   ca.fmin(u[0], u[1]), ca.fmax(u[0], u[1]))
    return StaticModel(
        name="minmax", description="fmin / fmax test",
        inputs=(Variable("a", "1", 0.0), Variable("b", "1", 0.0)),
        outputs=tuple(Variable(f"y{i}", "1", 0.0) for i in range(6)), parameters=(),
        output=ca.Function("output", [t, u, p], [y], ["t", "u", "p"], ["y"]))


@pytest.mark.parametrize("inline", [True, False])
def test_fmin_fmax_return_the_other_argument_of_a_nan(tmp_path: Path, inline: bool) -> None:
    options = CodegenOptions(inline_min_max=inline)
    unit = Unit(build_fmu(_min_max_model(), tmp_path, codegen=options, cache=False).path,
                tmp_path / "x")
    inst = Instance(unit, "m")
    inst.start()
    for a, b in [(-1.0, 2.5), (-4.0, -3.0), (4.0, 1.5), (9.0, 7.0), (2.0, 2.0), (-0.5, 0.0)]:
        inst.set({"a": a, "b": b})
        root = math.sqrt(a) if a >= 0 else math.nan
        want = [np.fmin(root, b), np.fmin(b, root), np.fmax(root, b), np.fmax(b, root),
                min(a, b), max(a, b)]  # numpy's fmin/fmax: C99's NaN rule
        assert inst.get([f"y{i}" for i in range(6)]) == want, (a, b)
    inst.free()
