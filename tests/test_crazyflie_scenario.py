"""The crazyflie plant in scenarios: validation of its parameters and timing, a short run
through today's master, and the FMU build refusing another integration step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from niswarm.fmus import build_fmu
from niswarm.models import crazyflie_model
from niswarm.orchestrator import loads_scenario, run_scenario, validate_file

ROOT = Path(__file__).resolve().parents[1]
EXP1_CF = ROOT / "scenarios" / "exp1_crazyflie.toml"


def _variant(tmp_path: Path, *changes: tuple[str, str]) -> Path:
    text = EXP1_CF.read_text()
    for old, new in changes:
        assert old in text, f"test setup: {old!r} not in exp1_crazyflie.toml"
        text = text.replace(old, new, 1)
    path = tmp_path / "variant.toml"
    path.write_text(text)
    return path


def test_shipped_crazyflie_scenario_is_valid() -> None:
    assert validate_file(EXP1_CF) == []


def test_bad_interface_and_integration_step_are_reported_with_their_fields(tmp_path: Path) -> None:
    path = _variant(tmp_path, ("setpoint_interface = 0.0 }", "setpoint_interface = 3.0 }"),
                    ("integration_step = 0.001 ", "integration_step = 0.002 "))
    problems = {(p.path, p.message.split(" (")[0]) for p in validate_file(path)}
    assert ("plant.parameters", "'setpoint_interface' must be one of 0") in problems
    assert any(p == "simulation.integration_step" and m.startswith("must be 0.001 s with the 'crazyflie' plant")
               for p, m in problems)


def test_communication_step_must_be_whole_ticks(tmp_path: Path) -> None:
    path = _variant(tmp_path, ("communication_step = 0.01 ", "communication_step = 0.0125 "),
                    ("duration = 40.0", "duration = 40.0"))
    assert any(p.path == "simulation.communication_step" and "whole number of 0.001 s firmware ticks" in p.message
               for p in validate_file(path))


def test_build_refuses_another_integration_step(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="needs integration_step = 0.001 s"):
        build_fmu(crazyflie_model(), tmp_path, integration_step=0.002)


def test_short_run_through_the_master_holds_the_formation() -> None:
    text = EXP1_CF.read_text().replace("duration = 40.0", "duration = 3.0")
    result = run_scenario(loads_scenario(text, base_dir=ROOT / "scenarios"))
    assert result.completed, result.status
    rec = result.recording
    e = np.linalg.norm(np.asarray(rec.e), axis=2)
    assert np.all(np.isfinite(e)) and e[-1].max() < e[0].max()  # converging from the start offsets
    assert np.asarray(rec.thrust).shape[-1] == 4  # the plant reports its motor thrusts


_IMU_KALMAN = ("[outputs]", "[measurement]\nposition_noise_std = 0.1\n\n[estimator]\nkind = \"imu-kalman\"\n"
                            "acceleration_psd = 1e-5\nbias_psd = 1e-6\n\n[outputs]")


def test_imu_kalman_is_accepted_and_every_crazyflie_gets_its_own_imu_seed(tmp_path: Path) -> None:
    from niswarm.orchestrator._run import _with_imu_seeds
    from niswarm.orchestrator.scenario import load_scenario

    path = _variant(tmp_path, _IMU_KALMAN)
    assert validate_file(path) == []
    seeds = [a.plant.parameters["imu_seed"] for a in _with_imu_seeds(load_scenario(path).scenario).agents]
    assert len(set(seeds)) == 4 and all(s == int(s) and 0 <= s < 2**53 for s in seeds)


def test_crazyflie_command_limits_are_the_attitude_chain_and_none_for_velocity() -> None:
    from niswarm.orchestrator._run import _command_limits
    from niswarm.orchestrator.scenario import load_scenario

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


def test_shipped_exp2_crazyflie_is_valid_and_its_certificate_fails_at_the_radio_latency() -> None:
    from niswarm.orchestrator.scenario import certify, loads_scenario as loads

    exp2 = ROOT / "scenarios" / "exp2_crazyflie.toml"
    assert validate_file(exp2) == []
    late = exp2.read_text().replace("\ndelay_steps = 0 ", "\ndelay_steps = 1 ", 1)
    horizontal = certify(loads(late).scenario).agents[0]
    # the stock firmware's attitude loop at sigma = 20: stable without latency, not at 10 ms
    # (benchmarks/crazyflie_certificate.py: 0.999096 / 1.000847 on exp1's graph, whose L_ii
    # share exp2's largest eigenvalue 4.5616)
    assert horizontal.label == "crazyflie horizontal" and horizontal.max_stable_delay == 0
    assert horizontal.sampled.spectral_radius == pytest.approx(0.999096, abs=1e-6)
    assert horizontal.delayed_spectral_radius == pytest.approx(1.000847, abs=1e-6)
