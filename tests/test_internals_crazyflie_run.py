"""The crazyflie plant in the run's set-up (orchestrator/_run.py internals): the on-board
estimator's IMU seeds and the command limits behind the saturation metrics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from run_helpers import crazyflie_variant

from niswarm.orchestrator import validate_file
from niswarm.orchestrator._run import _command_limits, _with_imu_seeds
from niswarm.orchestrator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
EXP1_CF = ROOT / "scenarios" / "exp1_crazyflie.toml"


_IMU_KALMAN = ("[outputs]", "[measurement]\nposition_noise_std = 0.1\n\n[estimator]\nkind = \"imu-kalman\"\n"
                            "acceleration_psd = 1e-5\nbias_psd = 1e-6\n\n[outputs]")


def test_imu_kalman_is_accepted_and_every_crazyflie_gets_its_own_imu_seed(tmp_path: Path) -> None:
    path = crazyflie_variant(tmp_path, _IMU_KALMAN)
    assert validate_file(path) == []
    seeds = [a.plant.parameters["imu_seed"] for a in _with_imu_seeds(load_scenario(path).scenario).agents]
    assert len(set(seeds)) == 4 and all(s == int(s) and 0 <= s < 2**53 for s in seeds)


def test_crazyflie_command_limits_are_the_attitude_chain_and_none_for_velocity() -> None:
    sc = load_scenario(EXP1_CF).scenario
    names = [a.name for a in sc.agents]
    lim = _command_limits(sc, names)[0]
    # 4 motors at MAX_THRUST = 60000 of 65535 on THRUST_MAX = 0.12 N each, over 31.9 g
    assert lim.a_z_max == pytest.approx(4 * 0.12 * 60000 / 65535 / 0.0319, rel=1e-12)
    assert (lim.a_z_min, lim.tilt_max, lim.gravity) == (0.0, pytest.approx(np.radians(20.0)), 9.81)
    hover_tilted = np.array([[9.81 * np.tan(np.radians(19.0)), 0.0, 0.0], [9.81 * np.tan(np.radians(21.0)), 0.0, 0.0]])
    assert lim.saturated(hover_tilted).tolist() == [False, True]
    vel = sc.model_copy(update={"plant": sc.plant.model_copy(update={"parameters": {"setpoint_interface": 1.0}})})
    assert _command_limits(vel, names) == [None] * 4
