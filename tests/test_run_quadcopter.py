"""Quadcopter FMUs (Crazyflie limits) flying Exp 1 and Exp 2 under the NI outer loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.models import QuadcopterParams
from niswarm.orchestrator import load_scenario, run_scenario


@pytest.fixture(scope="module", params=["exp1", "exp2"])
def flight(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp(f"quad-{request.param}")
    result = run_scenario(load_scenario(SCENARIOS / f"{request.param}.toml"), out_dir=out, progress=False)
    assert str(result.status) == "completed"
    return dict(np.load(out / "results.npz"))


def _worst(data: dict, lo: float, hi: float) -> float:
    t = data["t"]
    window = (t >= lo) & (t < hi)
    return float(np.linalg.norm(data["e"][window], axis=2).max())


def test_tracking_error_bounds(flight: dict) -> None:
    # issue 4: < 5 cm by t = 10 s and < 1 cm by 15 s while the targets are static,
    # back under 5 cm by t = 32 s after they start moving at t = 25 s.
    assert _worst(flight, 10.0, 25.0) < 0.05
    assert _worst(flight, 15.0, 25.0) < 0.01
    assert _worst(flight, 32.0, 40.01) < 0.05


def test_no_nan_and_limits_hold(flight: dict) -> None:
    params = QuadcopterParams()
    for key in ("y", "q", "thrust", "u"):
        assert np.isfinite(flight[key]).all(), key
    q = flight["q"]
    np.testing.assert_allclose(np.linalg.norm(q, axis=2), 1.0, atol=1e-9)
    # tilt = angle between body z and world z: cos(tilt) = 1 - 2 (qx^2 + qy^2)
    tilt = np.arccos(np.clip(1 - 2 * (q[..., 1] ** 2 + q[..., 2] ** 2), -1, 1))
    assert tilt.max() <= params.tilt_max + np.radians(0.5)  # 0.5 deg: attitude-loop transient
    assert flight["thrust"].min() >= params.motor_thrust_min - 1e-12
    assert flight["thrust"].max() <= params.motor_thrust_max + 1e-12


def test_per_agent_plants_mix_quadcopters_and_double_integrators(tmp_path_factory: pytest.TempPathFactory) -> None:
    from run_helpers import variant

    tmp = tmp_path_factory.mktemp("mixed")
    path = variant(tmp, "exp1", replace={
        'name = "cf2"\nposition = [0.4, 0.7, 0.6]':
        'name = "cf2"\nposition = [0.4, 0.7, 0.6]\nplant = { model = "double-integrator" }'})
    result = run_scenario(load_scenario(path), out_dir=tmp / "out", progress=False)
    assert str(result.status) == "completed"
    data = dict(np.load(tmp / "out" / "results.npz"))
    assert "thrust" not in data  # only recorded when every plant reports motor thrusts
    np.testing.assert_array_equal(data["q"][:, 1], np.broadcast_to([1.0, 0, 0, 0], data["q"][:, 1].shape))
    assert _worst(data, 15.0, 25.0) < 0.01  # the same bound as the all-quadcopter flight
    run = json.loads((tmp / "out" / "run.json").read_text())
    assert len(run["fmus"]) == 3  # controller, quadcopter, double integrator
