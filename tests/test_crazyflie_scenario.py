"""The crazyflie plant in scenarios: validation of its parameters and timing, a short run
through today's master, and the FMU build refusing another integration step."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest
from run_helpers import crazyflie_variant

from niswarm.fmus import build_fmu
from niswarm.models import crazyflie_model
from niswarm.orchestrator import loads_scenario, run_scenario, validate_file, validate_scenario
from niswarm.orchestrator.scenario import certify

ROOT = Path(__file__).resolve().parents[1]
EXP1_CF = ROOT / "scenarios" / "exp1_crazyflie.toml"


def test_shipped_crazyflie_scenario_is_valid() -> None:
    assert validate_file(EXP1_CF) == []


def test_bad_interface_and_integration_step_are_reported_with_their_fields(tmp_path: Path) -> None:
    path = crazyflie_variant(tmp_path, ("setpoint_interface = 0.0,", "setpoint_interface = 3.0,"),
                             ("integration_step = 0.001 ", "integration_step = 0.002 "))
    problems = {(p.path, p.message.split(" (")[0]) for p in validate_file(path)}
    assert ("plant.parameters", "'setpoint_interface' must be one of 0") in problems
    assert any(p == "simulation.integration_step" and m.startswith("must be 0.001 s with the 'crazyflie' plant")
               for p, m in problems)


def test_communication_step_must_be_whole_ticks(tmp_path: Path) -> None:
    path = crazyflie_variant(tmp_path, ("communication_step = 0.01 ", "communication_step = 0.0125 "),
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


def test_shipped_exp2_crazyflie_is_valid_and_its_certificate_fails_at_the_radio_latency() -> None:
    exp2 = ROOT / "scenarios" / "exp2_crazyflie.toml"
    assert validate_file(exp2) == []
    late = exp2.read_text().replace("\ndelay_steps = 0 ", "\ndelay_steps = 1 ", 1)
    # one verdict in check, validate and run: validation refuses the 10 ms latency, at its field
    problems = validate_scenario(tomllib.loads(late))
    assert [p.path for p in problems] == ["measurement.delay_steps"]
    assert "crazyflie horizontal" in problems[0].message and "1.00085" in problems[0].message
    assert "largest stable latency is 0 steps" in problems[0].message  # as the certificate's max_stable_delay
    horizontal = certify(loads_scenario(late, allow_unstable=True).scenario).agents[0]
    # the stock firmware's attitude loop at sigma = 20: stable without latency, not at 10 ms
    # (benchmarks/crazyflie_certificate.py: 0.999096 / 1.000847 on exp1's graph, whose L_ii
    # share exp2's largest eigenvalue 4.5616)
    assert horizontal.label == "crazyflie horizontal" and horizontal.max_stable_delay == 0
    assert horizontal.sampled.spectral_radius == pytest.approx(0.999096, abs=1e-6)
    assert horizontal.delayed_spectral_radius == pytest.approx(1.000847, abs=1e-6)
