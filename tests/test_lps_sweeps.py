"""The shipped LPS sweep files (sweeps/lps_noise.toml on exp1_crazyflie, sweeps/lps_noise_exp2.toml
on exp2_crazyflie): every case validates, the grid is the 3 x 3 x 3 one docs/realism.md
prints, and each case flies TDoA2 ranges (no white fixes left) into imu-kalman."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from niswarm.orchestrator.sweep import expand_cases, load_sweep, validate_cases

ROOT = Path(__file__).resolve().parents[1]
GRID = list(itertools.product([0.05, 0.15, 0.3], [0.0, 0.05, 0.2], [0.0, 0.05, 0.2]))


@pytest.mark.parametrize(("file", "agents", "groups"), [("lps_noise.toml", 4, 1), ("lps_noise_exp2.toml", 6, 2)])
def test_lps_sweep_cases(file: str, agents: int, groups: int) -> None:
    loaded = load_sweep(ROOT / "sweeps" / file)
    cases = expand_cases(loaded)
    assert [tuple(v for _, v in c.values) for c in cases] == GRID
    assert len({c.seed for c in cases}) == len(GRID)  # derived: one seed per case
    for case, (noise, nlos, survey) in zip(cases, GRID):
        lps = validate_cases(loaded, [case])[0].scenario
        assert (len(lps.agents), len(lps.groups)) == (agents, groups)
        assert lps.simulation.duration == 25.0
        assert lps.lps.mode.value == "tdoa2"
        assert (lps.lps.range_noise_std, lps.lps.nlos_probability, lps.lps.survey_error_std) == (noise, nlos, survey)
        assert lps.lps.nlos_mean_duration == 0.5
        assert lps.measurement.position_noise_std == 0.0 and lps.measurement.outlier_probability == 0.0
        assert lps.estimator.kind.value == "imu-kalman" and lps.estimator.fix_std == 0.15
