"""The SNI controller FMU against closed forms and an independent scipy discretisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.fmi1 import FMICallException
from fmu_helpers import Instance, Unit
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from niswarm.fmus import build_fmu
from niswarm.models import controller_model

XI = ["xi.x", "xi.y", "xi.z"]
U = ["u.x", "u.y", "u.z"]
# N(s) = -(s + 1)/(s + 10) = -1 + 9/(s + 10): A = -10, B = 1, C = 9, D = -1.
PAPER = ([[-10.0]], [1.0], [9.0], -1.0)


@pytest.fixture(scope="module")
def fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_fmu(controller_model(*PAPER, sigma=1.0), tmp_path_factory.mktemp("ctrl")).path


@pytest.fixture(scope="module")
def unit(fmu: Path, tmp_path_factory: pytest.TempPathFactory) -> Unit:
    return Unit(fmu, tmp_path_factory.mktemp("ctrl_unit"))


def _step_input() -> np.ndarray:
    return np.array([(0.0, 1.0, 0.0, 0.0)], dtype=[("time", float)] + [(n, float) for n in XI])


@pytest.mark.parametrize("step", [1e-3, 0.01, 0.0123])  # 0.0123: not a multiple of 1 ms
def test_unit_step_response(fmu: Path, step: float) -> None:
    res = simulate_fmu(str(fmu), stop_time=2.0, step_size=step, output_interval=step,
                       input=_step_input(), output=U)
    t = res["time"]
    exact = -0.1 - 0.9 * np.exp(-10.0 * t)
    # The exact ZOH discretisation of a constant input is exact: the 1e-6 bound
    # holds with many orders of magnitude to spare (observed ~1e-15).
    assert np.max(np.abs(res["u.x"] - exact)) < 1e-6
    assert np.all(res["u.y"] == 0.0) and np.all(res["u.z"] == 0.0)


def test_parameters_settable_before_initialisation(fmu: Path) -> None:
    """sigma = 3 and N(s) = -(s + 2)/(s + 5) = -1 + 3/(s + 5) set as start values."""
    start = {"sigma": 3.0, "A[1,1]": -5.0, "B[1]": 1.0, "C[1]": 3.0, "D": -1.0}
    res = simulate_fmu(str(fmu), stop_time=1.0, step_size=0.01, input=_step_input(),
                       start_values=start, output=["u.x"])
    exact = 3.0 * (-0.4 - 0.6 * np.exp(-5.0 * res["time"]))  # sigma N(s) / s step response
    assert np.max(np.abs(res["u.x"] - exact)) < 1e-6


def test_feedthrough_is_immediate(unit: Unit) -> None:
    inst = Instance(unit, "feed")
    inst.start({"sigma": 2.0})
    assert inst.get(U) == [0.0, 0.0, 0.0]
    inst.set({"xi.y": 0.5})
    assert inst.get(U) == [0.0, -1.0, 0.0]  # u = sigma D xi with x_c = 0
    inst.free()


def test_initial_controller_state_is_a_parameter(fmu: Path) -> None:
    """x_c(0) = 0.5 on axis x, xi = 0: u_x(t) = sigma C 0.5 e^(-10 t) = 4.5 e^(-10 t)."""
    res = simulate_fmu(str(fmu), stop_time=1.0, step_size=0.01, output=["u.x", "u.y"],
                       start_values={"init_xc.x[1]": 0.5})
    assert np.max(np.abs(res["u.x"] - 4.5 * np.exp(-10.0 * res["time"]))) < 1e-12
    assert np.all(res["u.y"] == 0.0)


def _second_order() -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    # N(s) = -(s^2 + 3 s + 1)/(s^2 + 5 s + 6), controllable canonical form.
    a = np.array([[-5.0, -6.0], [1.0, 0.0]])
    # C = num - D den (lower coefficients) with D = -1: (-3 + 5, -1 + 6).
    return a, np.array([1.0, 0.0]), np.array([2.0, 5.0]), -1.0


def _reference(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, sigma: float,
               xi: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """u at every communication point by scipy's expm, per axis (independent of the C code)."""
    n = a.shape[0]
    x = np.zeros((3, n))
    out = []
    for xi_k, h in zip(xi, steps):
        out.append(sigma * (x @ c + d * xi_k))
        m = np.zeros((n + 1, n + 1))
        m[:n, :n], m[:n, n] = a * h, b * h
        e = expm(m)
        x = x @ e[:n, :n].T + np.outer(xi_k, e[:n, n])
    out.append(sigma * (x @ c + d * xi[-1]))
    return np.array(out)


def test_second_order_variable_steps_match_scipy(tmp_path: Path) -> None:
    a, b, c, d = _second_order()
    built = build_fmu(controller_model(a, b, c, d, sigma=4.0, name="ctrl2"), tmp_path)
    inst = Instance(Unit(built.path, tmp_path / "u"), "ctrl2")
    inst.start()
    rng = np.random.default_rng(7)
    steps = rng.choice([0.01, 0.003, 0.0257], size=120)  # varying h: the cache must follow
    xi = rng.normal(size=(120, 3))
    times = np.concatenate([[0.0], np.cumsum(steps)])
    got = []
    for xi_k, t, h in zip(xi, times, steps):
        inst.set(dict(zip(XI, xi_k)))
        got.append(inst.get(U))
        inst.slave.doStep(float(t), float(h))
    got.append(inst.get(U))
    ref = _reference(a, b, c, d, 4.0, xi, steps)
    # Both are exact discretisations; they differ by round-off in expm (1e-12 is ~1e4 eps).
    assert np.max(np.abs(np.array(got) - ref)) < 1e-12 * max(1.0, np.max(np.abs(ref)))
    inst.free()


def test_no_feedthrough_when_d_is_zero(tmp_path: Path) -> None:
    """N(s) = 9/(s + 10): D = 0 is structural, so u(0+) = 0 whatever xi is."""
    built = build_fmu(controller_model([[-10.0]], [1.0], [9.0], 0.0, sigma=1.0, name="ctrl0"),
                      tmp_path)
    unit = Unit(built.path, tmp_path / "u")
    assert "D" not in unit.vr
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in unit.md.outputs}
    assert deps == {"u.x": [], "u.y": [], "u.z": []}
    inst = Instance(unit, "c0")
    inst.start()
    inst.set({"xi.x": 1.0})
    assert inst.get(["u.x"]) == [0.0]
    inst.slave.doStep(0.0, 0.1)
    assert inst.get(["u.x"])[0] == pytest.approx(0.9 * (1.0 - np.exp(-1.0)), abs=1e-12)
    inst.free()


def test_ten_instances_with_different_sigma(unit: Unit) -> None:
    sigmas = np.linspace(0.5, 14.0, 10)
    insts = [Instance(unit, f"c{i}") for i in range(10)]
    for i, (inst, s) in enumerate(zip(insts, sigmas)):
        inst.start({"sigma": float(s)})
        inst.set({"xi.z": 1.0 + i})
    h, n = 0.01, 37
    for k in range(n):  # interleaved
        for inst in insts:
            inst.slave.doStep(k * h, h)
    t = n * h
    for i, (inst, s) in enumerate(zip(insts, sigmas)):
        exact = s * (1.0 + i) * (-0.1 - 0.9 * np.exp(-10.0 * t))
        assert inst.get(["u.z"])[0] == pytest.approx(exact, abs=1e-12 * s * (1 + i))
        inst.free()


def test_state_round_trip_reset_and_errors(unit: Unit) -> None:
    inst = Instance(unit, "snap")
    inst.start()

    def run(k0: int) -> list[float]:
        for k in range(k0, k0 + 25):
            inst.set({"xi.x": np.cos(0.3 * k)})
            inst.slave.doStep(k * 0.01, 0.01)
        return inst.get(U)

    run(0)
    state = inst.slave.getFMUstate()
    first = run(25)
    inst.slave.setFMUstate(state)
    assert run(25) == first
    inst.slave.freeFMUstate(state)
    with pytest.raises(FMICallException):
        inst.set({"xi.x": float("inf")})
    assert any("'xi.x' must be finite" in m for s, m in inst.messages if s == 3)
    inst.slave.reset()
    with pytest.raises(FMICallException):
        inst.start({"sigma": float("nan")})
    inst.slave.reset()
    inst.start()
    inst.set({"xi.x": 1.0})
    inst.slave.doStep(0.0, 0.2)
    assert inst.get(["u.x"])[0] == pytest.approx(-0.1 - 0.9 * np.exp(-2.0), abs=1e-12)
    inst.free()


def test_invalid_realisation_is_rejected() -> None:
    with pytest.raises(ValueError, match="'sigma' must be > 0"):
        controller_model(*PAPER, sigma=-1.0)
    with pytest.raises(ValueError, match="'B' must be 1 x 1"):
        controller_model([[-10.0]], [[1.0, 2.0]], [9.0], -1.0, sigma=1.0)
    with pytest.raises(ValueError, match="'A' must be finite"):
        controller_model([[float("nan")]], [1.0], [9.0], -1.0, sigma=1.0)
    with pytest.raises(ValueError, match="'initial_state' must be a finite \\(3, 1\\) array"):
        controller_model(*PAPER, sigma=1.0, initial_state=[1.0, 2.0])


@pytest.fixture(scope="module")
def third_order(tmp_path_factory: pytest.TempPathFactory) -> Unit:
    a = np.diag([-1.0, -2.0, -3.0])
    built = build_fmu(controller_model(a, [1.0, 1.0, 1.0], [1.0, 1.0, 1.0], -1.0, sigma=1.0,
                                       name="ctrl3"), tmp_path_factory.mktemp("ctrl3"))
    return Unit(built.path, tmp_path_factory.mktemp("ctrl3_unit"))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_any_realisation_set_as_parameters_matches_scipy(third_order: Unit, seed: int) -> None:
    """Random 3rd-order (A, B, C, D, sigma) set before initialisation, random steps."""
    rng = np.random.default_rng(seed)
    a, b, c = rng.normal(scale=3.0, size=(3, 3)), rng.normal(size=3), rng.normal(size=3)
    d, sigma = float(rng.normal()), float(rng.uniform(0.1, 30.0))
    params = {"sigma": sigma, "D": d}
    params |= {f"A[{i + 1},{j + 1}]": float(a[i, j]) for i in range(3) for j in range(3)}
    params |= {f"B[{i + 1}]": float(b[i]) for i in range(3)}
    params |= {f"C[{i + 1}]": float(c[i]) for i in range(3)}
    inst = Instance(third_order, "rand")
    inst.start(params)
    steps = rng.choice([0.001, 0.01, 0.0173, 0.05], size=30)
    xi = rng.normal(size=(30, 3))
    got = []
    for k, (xi_k, h) in enumerate(zip(xi, steps)):
        inst.set(dict(zip(XI, xi_k)))
        got.append(inst.get(U))
        inst.slave.doStep(float(np.sum(steps[:k])), float(h))
    got.append(inst.get(U))
    inst.free()
    ref = _reference(a, b, c, d, sigma, xi, steps)
    # Two exact discretisations (Taylor scaling-and-squaring in C vs scipy's Pade):
    # round-off relative to the trajectory's size, amplified by at most ||A|| h ~ 1.
    assert np.max(np.abs(np.array(got) - ref)) < 1e-10 * max(1.0, float(np.max(np.abs(ref))))
