"""The RK4 stability limit of a plant (niswarm.models.rk4_stability_step) against RK4's
amplification factor and against the blow-up of the plant's own RK4 integration, and the
validator's problem past it."""

from __future__ import annotations

import tomllib
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from niswarm.models import (
    RK4_REAL_AXIS_LIMIT,
    PlantKind,
    plant_spec,
    rk4_amplification,
    rk4_stability_step,
)
from niswarm.orchestrator import ScenarioError, loads_scenario

ROOT = Path(__file__).resolve().parents[1]


def test_the_real_axis_limit_is_where_the_amplification_reaches_one() -> None:
    # the root of |R(z)| = 1 on the negative real axis
    assert abs(abs(rk4_amplification(-RK4_REAL_AXIS_LIMIT)) - 1.0) < 1e-12
    assert abs(rk4_amplification(-0.99 * RK4_REAL_AXIS_LIMIT)) < 1.0
    assert abs(rk4_amplification(-1.01 * RK4_REAL_AXIS_LIMIT)) > 1.0


def test_the_quadcopter_limit_is_set_by_its_attitude_poles() -> None:
    # the inner loop's triple attitude pole p = 35 rad/s (docs/quadcopter.md) is the
    # fastest real mode at hover: the limit is 2.7853 / 35 s
    limit = rk4_stability_step(plant_spec(PlantKind.QUADCOPTER).model())
    assert limit == pytest.approx(RK4_REAL_AXIS_LIMIT / 35.0, rel=1e-4)
    assert rk4_stability_step(plant_spec(PlantKind.DOUBLE_INTEGRATOR).model()) == float("inf")


def _rk4_growth(parameters: dict[str, float], h: float, steps: int) -> float:
    """|x_n - x_eq| / |x_0 - x_eq| after n steps (attitude, body rates, thrusts: the modes the inner
    loop holds; position and velocity are neutral) of the quadcopter's RK4 integration at step h from
    hover with a small body-rate perturbation (the FMU's RK4 and quaternion projection)."""
    model = plant_spec(PlantKind.QUADCOPTER).model()
    p = np.array([parameters.get(v.name, v.start) for v in model.parameters])
    u = np.array([v.start for v in model.inputs])
    x_eq = np.asarray(ca.DM(model.init(p)).full()).ravel()
    f = lambda x: np.asarray(model.ode(x, u, p).full()).ravel()  # noqa: E731
    project = lambda x: np.asarray(model.project(x).full()).ravel()  # noqa: E731
    x = x_eq.copy()
    x[10:13] += 1e-4  # omega [rad/s]
    d0 = np.linalg.norm(x[6:17] - x_eq[6:17])
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = project(x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
        if not np.all(np.isfinite(x)):
            return float("inf")
    return float(np.linalg.norm(x[6:17] - x_eq[6:17]) / d0)


@pytest.mark.parametrize("parameters", [{}, {"motor_tau": 0.002}], ids=["default", "fast-motors"])
def test_the_stated_limit_is_where_the_plants_integration_blows_up(parameters: dict[str, float]) -> None:
    limit = rk4_stability_step(plant_spec(PlantKind.QUADCOPTER).model(), parameters)
    # 3 % inside the limit the perturbation shrinks over 400 steps; 3 % outside it has
    # grown by > 1e3 (|R| ≈ 0.88 and 1.13 per step for a real mode; the triple attitude pole
    # first grows it transiently, the saturations then bound the unstable one)
    assert _rk4_growth(parameters, 0.97 * limit, 400) < 0.5
    assert _rk4_growth(parameters, 1.03 * limit, 400) > 1e3


def _exp1(**simulation: float) -> dict:
    table = tomllib.loads((ROOT / "scenarios" / "exp1.toml").read_text())
    table["simulation"].update(simulation)
    return table


def _step_problems(table: dict) -> list[str]:
    try:
        loads_scenario(table, file="exp1.toml", allow_unstable=True)
    except ScenarioError as exc:
        return [p.message for p in exc.problems if p.path == "simulation.integration_step"]
    return []


def test_validate_refuses_a_step_past_the_plants_limit() -> None:
    limit = RK4_REAL_AXIS_LIMIT / 35.0
    assert _step_problems(_exp1(communication_step=0.1, integration_step=0.05)) == []
    (message,) = _step_problems(_exp1(communication_step=0.1, integration_step=0.1))
    assert message.startswith("0.1 s is beyond the RK4 stability limit of plant (quadcopter): "
                              f"{limit:.4g} s")
    fast = _exp1()
    fast["plant"]["parameters"] = {"motor_tau": 0.002}  # a limit below the default 1 ms
    (message,) = _step_problems(fast)
    assert "plant (quadcopter)" in message
