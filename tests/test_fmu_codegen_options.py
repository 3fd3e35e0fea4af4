"""The code-generation options (CSE, hoisted ODE invariants, inline fmin/fmax, the discrete
models' shared correction) change the C code but not one bit of the results: every option
on and every option off give the same trajectory of the quadcopter FMU, and the estimator
FMUs (the Crazyflie EKF, imu_kalman) with the correction evaluated once or twice per step
the same outputs, whether the outputs are read before each step or not, also across
fmi2GetFMUstate / fmi2SetFMUstate; the inline fmin/fmax follow C99's NaN rule."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmu_helpers import Instance, Unit

from niswarm.fmus import CodegenOptions, build_fmu
from niswarm.models import (
    CRAZYFLIE_INPUT_NAMES,
    CRAZYFLIE_STATE_NAMES,
    StaticModel,
    Variable,
    cf_ekf_model,
    crazyflie_model,
    crazyflie_step_function,
    imu_kalman_model,
    quadcopter_model,
)

ALL_OFF = CodegenOptions(cse=False, hoist_invariants=False, inline_min_max=False,
                         share_correction=False)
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
    # the model table's entry after it: how many invariants the ODE takes (> 0 when hoisted)
    tail = default.rsplit("{quadcopter_ode_invariants, quadcopter_ode_invariants_work},", 1)[1]
    assert int(tail.split(",")[0]) > 0


def test_the_crazyflie_held_part_once_per_sub_step_gives_the_same_bits(tmp_path: Path) -> None:
    """The crazyflie plant's ODE part of the states its tick holds (PWM -> voltage -> thrust
    fit -> rotor speed command) once per sub-step instead of in every RK4 stage: the same
    bits as without any hoisting (FMU state restored halfway, commands moving the vehicle)."""
    model = crazyflie_model()
    units = {name: Unit(build_fmu(model, tmp_path / name, codegen=options, cache=name == "default").path,
                        tmp_path / name / "x")
             for name, options in (("default", CodegenOptions()),
                                   ("plain", CodegenOptions(hoist_invariants=False)))}
    with zipfile.ZipFile(units["default"].fmu) as z:
        table = z.read("sources/crazyflie_model.c").decode()
    tail = table.rsplit("{crazyflie_ode_held, crazyflie_ode_held_work},", 1)[1]
    held, moving = (int(v) for v in tail.split("}")[0].split(","))
    assert held > 0 and moving == 17  # the held part's size; the 17 body states move
    ref = _trajectory(units["plain"], h=0.01, steps=120)
    got = _trajectory(units["default"], h=0.01, steps=120)
    assert np.array_equal(ref, got)  # bit for bit
    still = _trajectory(units["plain"], h=0.01, steps=120, commanded=False)
    assert np.abs(ref[:, 0:3] - still[:, 0:3]).max() > 0.05


def test_the_crazyflie_fmu_gives_the_bits_of_its_casadi_step(tmp_path: Path) -> None:
    """The FMU's 1 ms doStep (the held part once per sub-step, the RK4 loops over the 17
    moving states only, the tick's run-time branch by rate) against the unsplit CasADi graph
    of the same sub-step (RK4 of ``TICK``, projection, the selecting tick), bit for bit over
    0.3 s of commands (every firmware rate, the motors moving)."""
    model = crazyflie_model()
    unit = Unit(build_fmu(model, tmp_path / "cf").path, tmp_path / "cf" / "x")
    inst = Instance(unit, "cf")
    inst.start()
    step, init = crazyflie_step_function(substeps=1)
    p = [v.start for v in model.parameters]
    x = init(p)
    u = np.array([v.start for v in model.inputs])
    ix = {n: i for i, n in enumerate(CRAZYFLIE_STATE_NAMES)}
    names = [f"{s}.{c}" for s in ("pos", "vel", "omega") for c in "xyz"] + [f"pwm.{k}" for k in range(1, 5)]
    moved = 0.0
    for k in range(300):
        u[0:4] = (2.0 * math.sin(0.05 * k), 1.5 * math.cos(0.03 * k), math.sin(0.02 * k), 0.5)
        inst.set(dict(zip(CRAZYFLIE_INPUT_NAMES[0:4], u[0:4])))
        inst.slave.doStep(k * 1e-3, 1e-3)
        x = step(x, u, p)
        want = np.array([float(x[ix[n]]) for n in names])
        got = np.array(inst.get(names))
        assert np.array_equal(got.view(np.int64), want.view(np.int64)), k  # bit for bit
        moved = max(moved, abs(got[3]))
    inst.free()
    assert moved > 1e-3  # the commands act: the vehicle accelerates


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


_ANCHORS = [(-3.0, -3.0, 0.0), (3.0, -3.0, 0.0), (3.0, 3.0, 3.0), (-3.0, 3.0, 3.0)]


def _ekf_inputs(k: int) -> dict[str, float]:
    """A turning, climbing EKF with its 2 slots measured on alternate steps (ranges to
    anchors 1 and 2 of a vehicle on a 0.5 m circle)."""
    pos = np.array([0.5 * math.cos(0.01 * k), 0.5 * math.sin(0.01 * k), 1.0 + 0.001 * k])
    ranges = [float(np.linalg.norm(pos - np.array(a))) + 0.05 * math.sin(0.3 * k + j)
              for j, a in enumerate(_ANCHORS[:2])]
    return {"imu.acc.x": 0.3 * math.sin(0.05 * k), "imu.acc.y": -0.2, "imu.acc.z": 9.81,
            "imu.gyro.x": 0.02, "imu.gyro.y": -0.01, "imu.gyro.z": 0.2 * math.cos(0.02 * k),
            "uwb.z.1": ranges[0], "uwb.z.2": ranges[1], "uwb.ok.1": float(k % 2 == 0),
            "uwb.ok.2": float(k % 3 != 0)}


def _kalman_inputs(k: int) -> dict[str, float]:
    return {"imu.acc.x": 0.5 * math.sin(0.05 * k), "imu.acc.z": 9.81, "q.w": 1.0,
            "fix.x": 0.3 * math.sin(0.01 * k) + 0.05 * math.cos(1.7 * k), "fix.y": 0.1,
            "fix.z": 1.0 + 0.05 * math.sin(2.3 * k), "fix.valid": float(k % 4 == 0)}


_ESTIMATORS = {"cf_ekf": (lambda: cf_ekf_model(slots=2, anchors=4), _ekf_inputs,
                          {"uwb.mode": 0.0, "uwb.std": 0.25, "init_pos.z": 1.0,
                           **{f"anchor.{i}.{a}": v for i, anchor in enumerate(_ANCHORS, 1)
                              for a, v in zip("xyz", anchor)}}),
               "imu_kalman": (imu_kalman_model, _kalman_inputs, {"init_pos.z": 1.0})}


@pytest.fixture(scope="module", params=list(_ESTIMATORS))
def estimator(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory):  # noqa: ANN201
    make, inputs, params = _ESTIMATORS[request.param]
    out = tmp_path_factory.mktemp(f"{request.param}_variants")
    model = make()
    units = {name: Unit(build_fmu(model, out / name, codegen=CodegenOptions(share_correction=share),
                                  cache=False).path, out / name / "x")
             for name, share in (("once", True), ("twice", False))}
    return model.name, units, inputs, params


def _estimator_run(unit: Unit, inputs, params: dict[str, float], *, read: bool,  # noqa: ANN001
                   steps: int = 120) -> np.ndarray:
    """Every output per step (read before the step, the master's order, when ``read``; else
    only after the last step); at step 60, 15 steps taken and undone with fmi2SetFMUstate."""
    inst = Instance(unit, "e")
    inst.start(params)
    outputs = [v.name for v in unit.md.modelVariables if v.causality == "output"]
    rows = []
    h = 0.01
    for k in range(steps):
        if k == 60:
            state = inst.slave.getFMUstate()
            for j in range(15):
                inst.set(inputs(1000 + j))
                inst.get(outputs)
                inst.slave.doStep((k + j) * h, h)
            inst.slave.setFMUstate(state)
            inst.slave.freeFMUstate(state)
        inst.set(inputs(k))
        if read:
            rows.append(inst.get(outputs))
        inst.slave.doStep(k * h, h)
    rows.append(inst.get(outputs))
    inst.free()
    return np.array(rows)


@pytest.mark.parametrize("read", [True, False])
def test_the_estimators_correction_once_per_step_gives_the_same_bits(estimator, read: bool) -> None:  # noqa: ANN001
    name, units, inputs, params = estimator
    with zipfile.ZipFile(units["once"].fmu) as z:
        table = z.read(f"sources/{name}_model.c").decode()
    with zipfile.ZipFile(units["twice"].fmu) as z:
        plain = z.read(f"sources/{name}_model.c").decode()
    assert f"{{{name}_correct, {name}_correct_work}}" in table and "_correct" not in plain
    once = _estimator_run(units["once"], inputs, params, read=read)
    twice = _estimator_run(units["twice"], inputs, params, read=read)
    assert np.array_equal(once, twice)  # bit for bit
    # the measurements act (the comparison could fail): a run without them differs
    silent = _estimator_run(units["twice"], lambda k: {**inputs(k), **{
        n: 0.0 for n in ("uwb.ok.1", "uwb.ok.2", "fix.valid") if n in inputs(k)}},
        params, read=read)
    assert np.abs(twice[-1, 0:3] - silent[-1, 0:3]).max() > 1e-3
