"""The double-integrator FMU against p(t) = p0 + v0 t + a t^2 / 2 (RK4 is exact for it)."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmu_helpers import Instance, Unit

from niswarm.fmus import build_fmu
from niswarm.models import double_integrator_model

POS = ["pos.x", "pos.y", "pos.z"]
VEL = ["vel.x", "vel.y", "vel.z"]
ACC = ["a_cmd.x", "a_cmd.y", "a_cmd.z"]
# RK4 integrates a quadratic exactly; what is left is round-off of ~1e4 additions of
# O(1) numbers (~1e-12): 1e-9 is the bound with a wide margin.
TOL = 1e-9


@pytest.fixture(scope="module")
def fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(double_integrator_model(), tmp_path_factory.mktemp("di")).path


@pytest.fixture(scope="module")
def unit(fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Unit:
    return Unit(fmu, tmp_path_factory.mktemp("di_unit"))


def _exact(t: np.ndarray, p0: np.ndarray, v0: np.ndarray, a: np.ndarray) -> np.ndarray:
    return p0 + v0 * t[:, None] + 0.5 * a * t[:, None] ** 2


@pytest.mark.parametrize("step", [0.01, 0.0037])  # a multiple of 1 ms and one that is not
def test_constant_acceleration_through_simulate_fmu(fmu: Path, step: float) -> None:
    p0, v0, a = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.0, -1.2]), np.array([0.7, -0.4, 2.0])
    sig = np.array([(0.0, *a, 0.0)], dtype=[("time", float)] + [(n, float) for n in ACC]
                   + [("yaw_cmd", float)])
    start = {f"init_pos.{c}": p for c, p in zip("xyz", p0)}
    start |= {f"init_vel.{c}": v for c, v in zip("xyz", v0)}
    res = simulate_fmu(str(fmu), stop_time=3.0, step_size=step, output_interval=step, input=sig,
                       start_values=start, output=POS + VEL + ["q.w", "q.x", "omega.z"])
    t = res["time"]
    assert t.size > 100
    pos = np.column_stack([res[n] for n in POS])
    vel = np.column_stack([res[n] for n in VEL])
    assert np.max(np.abs(pos - _exact(t, p0, v0, a))) < TOL
    assert np.max(np.abs(vel - (v0 + a * t[:, None]))) < TOL
    assert np.all(res["q.w"] == 1.0) and np.all(res["q.x"] == 0.0) and np.all(res["omega.z"] == 0.0)


def test_integration_step_parameter_and_long_steps(unit: Unit) -> None:
    """A 0.25 s communication step with a 7 ms sub-step (35 full + one shortened)."""
    inst = Instance(unit, "long")
    inst.start({"integration_step": 0.007, "init_vel.z": 1.0})
    inst.set({"a_cmd.z": -9.81})
    for k in range(8):
        inst.slave.doStep(k * 0.25, 0.25)
    t = 2.0
    assert abs(inst.get(["pos.z"])[0] - (t - 0.5 * 9.81 * t * t)) < TOL
    inst.free()


def test_ten_instances_are_independent(unit: Unit) -> None:
    rng = np.random.default_rng(3)
    cases = [(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)) for _ in range(10)]
    insts = [Instance(unit, f"agent{i}") for i in range(10)]
    for inst, (p0, v0, a) in zip(insts, cases):
        inst.start({**{f"init_pos.{c}": p for c, p in zip("xyz", p0)},
                    **{f"init_vel.{c}": v for c, v in zip("xyz", v0)}})
        inst.set(dict(zip(ACC, a)))
    h, n = 0.01, 150
    for k in range(n):  # interleaved: any shared state would mix the trajectories
        for inst in insts:
            inst.slave.doStep(k * h, h)
    t = np.array([n * h])
    for inst, (p0, v0, a) in zip(insts, cases):
        assert np.max(np.abs(np.array(inst.get(POS)) - _exact(t, p0, v0, a)[0])) < TOL
        inst.free()


def _run(inst: Instance, k0: int, n: int, h: float = 0.01) -> list[float]:
    for k in range(k0, k0 + n):
        inst.set({"a_cmd.x": math.sin(0.1 * k)})
        inst.slave.doStep(k * h, h)
    return inst.get(POS + VEL)


def test_fmu_state_round_trip_and_serialization(unit: Unit) -> None:
    inst = Instance(unit, "snap")
    inst.start({"init_pos.x": 2.0})
    _run(inst, 0, 20)
    state = inst.slave.getFMUstate()
    first = _run(inst, 20, 30)
    blob = inst.slave.serializeFMUstate(state)
    inst.slave.setFMUstate(state)
    again = _run(inst, 20, 30)
    restored = inst.slave.deSerializeFMUstate(blob)
    inst.slave.setFMUstate(restored)
    third = _run(inst, 20, 30)
    assert first == again == third  # deterministic replay: bit-identical
    inst.slave.freeFMUstate(state)
    inst.slave.freeFMUstate(restored)
    inst.free()


def test_reset_restores_defaults(unit: Unit) -> None:
    inst = Instance(unit, "reset")
    inst.start({"init_pos.y": 5.0})
    inst.set({"a_cmd.y": 1.0})
    for k in range(10):
        inst.slave.doStep(0.1 * k, 0.1)
    inst.slave.reset()
    inst.start({"init_vel.y": 1.0})
    inst.slave.doStep(0.0, 0.5)
    assert inst.get(["pos.y", "a_cmd.y", "init_pos.y"]) == pytest.approx([0.5, 0.0, 0.0], abs=TOL)
    inst.free()


def _error_text(inst: Instance) -> str:
    return " | ".join(m for s, m in inst.messages if s == 3)


def test_invalid_calls_return_errors_with_messages(unit: Unit) -> None:
    inst = Instance(unit, "bad")
    with pytest.raises(FMICallException):
        inst.slave.doStep(0.0, 0.01)  # before initialisation
    assert "not allowed in state 'instantiated'" in _error_text(inst)
    inst.slave.reset()
    inst.start()
    with pytest.raises(FMICallException):
        inst.set({"a_cmd.x": float("nan")})
    assert "'a_cmd.x' must be finite" in _error_text(inst)
    with pytest.raises(FMICallException):  # in the error state everything but reset is refused
        inst.slave.doStep(0.0, 0.01)
    inst.slave.reset()
    inst.start()
    for call, text in ((lambda: inst.slave.setReal([9999], [1.0]), "value reference 9999"),
                       (lambda: inst.set({"pos.x": 1.0}), "'pos.x' is an output"),
                       (lambda: inst.set({"init_pos.x": 1.0}), "fixed parameter"),
                       (lambda: inst.slave.doStep(0.0, -0.1), "must be > 0"),
                       (lambda: inst.slave.getInteger([0]), "no Integer variables")):
        with pytest.raises(FMICallException):
            call()
        assert text in _error_text(inst)
        inst.slave.reset()
        inst.start()
    inst.slave.doStep(0.0, 0.1)  # still alive and usable
    assert inst.get(["pos.x"]) == [0.0]
    inst.free()


def test_rejected_instantiation_does_not_crash(unit: Unit) -> None:
    """A wrong GUID is refused (NULL instance), in a subprocess to prove no abort either way."""
    code = (
        "import sys\n"
        "from fmpy.fmi2 import FMU2Slave\n"
        f"s = FMU2Slave(guid='{{bad}}', unzipDirectory={str(unit.dir)!r}, "
        "modelIdentifier='double_integrator', instanceName='x')\n"
        "try:\n    s.instantiate()\nexcept Exception as e:\n    print('refused:', e)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert "refused" in proc.stdout and "does not match" in proc.stdout
