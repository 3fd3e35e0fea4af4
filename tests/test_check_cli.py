"""`niswarm check`: the certificate printed for the shipped scenarios and for a failing one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from niswarm.orchestrator.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_check_exp1_json_matches_analysis(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", "--json", str(ROOT / "scenarios/exp1.toml")]) == 0
    cert = json.loads(capsys.readouterr().out)
    assert cert["ok"] and cert["sni"]["ok"] and cert["dc_gain"] == pytest.approx(-0.1, abs=1e-12)
    # slowest closed-loop pair of s^3 + 10 s^2 + 20*0.438447 (s + 1) (analysis: -0.426969 +- 0.881172j)
    pole = cert["slowest_pole"]["pole"]
    assert pole["re"] == pytest.approx(-0.426969, abs=1e-6)
    assert abs(pole["im"]) == pytest.approx(0.881172, abs=1e-6)
    assert cert["sampled"]["spectral_radius"] < 1


def test_check_text_lists_every_condition(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(ROOT / "scenarios/exp2.toml")]) == 0
    out = capsys.readouterr().out
    assert "✓ N(s) strictly negative imaginary" in out
    assert "eta[A] (targets in scenario order): (0.5, 0.5, 0) for every agent" in out
    assert "eta[B] (targets in scenario order): (0, 0, 1) for every agent" in out
    assert "eig(L_ii) = {0.585786, 3.414214, 4.000000}" in out


def test_check_fails_when_the_step_is_too_large(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the certificate's largest stable step is ~0.122 s for exp1; 0.2 s must fail the
    # sampled-data condition (spectral radius > 1) while everything else holds.
    text = (ROOT / "scenarios/exp1.toml").read_text()
    text = text.replace("communication_step = 0.01", "communication_step = 0.2").replace(
        "integration_step = 0.001", "integration_step = 0.001")
    path = tmp_path / "coarse.toml"
    path.write_text(text)
    assert main(["check", "--json", str(path)]) == 1
    cert = json.loads(capsys.readouterr().out)
    assert cert["sni"]["ok"] and cert["assumptions"]["ok"]
    assert cert["sampled"]["spectral_radius"] > 1
    assert 0.01 < cert["sampled"]["max_stable_step"] < 0.2


def test_check_of_an_invalid_file_reports_problems(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text((ROOT / "scenarios/exp1.toml").read_text().replace("sigma = 20.0", "sigma = -2.0"))
    assert main(["check", str(path)]) == 1
    assert "controller.sigma: 'sigma' must be > 0 (got -2.0)" in capsys.readouterr().err
