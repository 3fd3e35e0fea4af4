"""Internals: the validator's RK4 step check made cheap without changing a value (issue 22
item 3).  The plant model is built once per kind, however many parameter sets a sweep's cases
check, and a conjugate pair (or a repeated mode) is scanned once: the limit stays exactly the
one of a scan of every eigenvalue."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np

from niswarm.models import PlantKind, plant_parameter_problems, plant_spec, rk4_stability_step
from niswarm.models._rk4_limit import _SLOW, _ray_limit, model_jacobian
from niswarm.orchestrator import loads_scenario
from niswarm.orchestrator.scenario import _step_checks

ROOT = Path(__file__).resolve().parents[1]


def test_a_conjugate_mode_has_exactly_the_same_limit() -> None:
    rng = np.random.default_rng(7)
    for re, im in zip(-rng.uniform(0.1, 500.0, 200), rng.uniform(0.0, 500.0, 200)):
        assert _ray_limit(complex(re, im)) == _ray_limit(complex(re, -im))


def _every_eigenvalue(parameters: dict[str, float]) -> float:
    """The limit as before issue 22: every eigenvalue scanned."""
    a = model_jacobian(plant_spec(PlantKind.QUADCOPTER).model(), parameters)
    return min((_ray_limit(complex(lam)) for lam in np.linalg.eigvals(a)
                if abs(lam) > _SLOW and lam.real < 0.0), default=float("inf"))


def test_the_limit_equals_a_scan_of_every_eigenvalue_on_random_parameters() -> None:
    model = plant_spec(PlantKind.QUADCOPTER).model()
    tunable = [v for v in model.parameters if v.start > 0.0 and not v.name.startswith("imu")]
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(16):
        parameters = {v.name: v.start * float(rng.uniform(0.7, 1.4)) for v in tunable}
        if plant_parameter_problems(PlantKind.QUADCOPTER, parameters):
            continue
        assert rk4_stability_step(model, parameters) == _every_eigenvalue(parameters)
        checked += 1
    assert checked >= 8  # most random sets are valid plants


def test_a_sweep_over_a_plant_parameter_builds_the_model_once() -> None:
    table = tomllib.loads((ROOT / "scenarios" / "exp1.toml").read_text())
    _step_checks._model.cache_clear()
    for tau in (0.02, 0.03, 0.04, 0.05):
        table["plant"]["parameters"] = {"motor_tau": tau}
        loads_scenario(table, file="<case>")
    info = _step_checks._model.cache_info()
    assert (info.misses, info.hits) == (1, 3)
    # the check still refuses a step past the limit: the default plant's fastest real modes
    # are the attitude poles at 35 rad/s, so h = 0.09 s > 2.785 / 35 = 0.0796 s
    table["plant"]["parameters"] = {}
    table["simulation"]["integration_step"] = 0.09
    try:
        loads_scenario(table, file="<case>")
    except ValueError as exc:
        assert "beyond the RK4 stability limit" in str(exc) and "0.07958 s" in str(exc)
    else:
        raise AssertionError("h = 0.09 s was not refused")
