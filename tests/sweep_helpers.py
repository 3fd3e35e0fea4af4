"""Shared helpers for the sweep tests: a small Monte Carlo sweep file and its FMUs."""

from __future__ import annotations

from pathlib import Path

from run_helpers import SCENARIOS

from niswarm.orchestrator import build_scenario_fmus


def scale_sweep(tmp: Path, *, base: str = "exp1.toml", repeats: int = 3, duration: float = 3.0,
                plant: str = "double-integrator", extra: str = "") -> Path:
    """``tmp/s.toml``: the scenario ``base`` with noisy positions, two sigmas (10, 20), each
    ``repeats`` times (seed 5), ``duration`` s simulated, no CSV; ``extra`` top-level lines."""
    path = tmp / "s.toml"
    path.write_text(f"""
name = "scale"
seed = 5
scenario = "{SCENARIOS / base}"
repeats = {repeats}
{extra}
[overrides]
"plant.model" = "{plant}"
"simulation.duration" = {duration}
"outputs.csv" = false
"measurement.position_noise_std" = 0.03
[[axes]]
path = "controller.sigma"
values = [10.0, 20.0]
""")
    return path


def case_fmus(loaded_case, fmu_dir: Path):  # noqa: ANN001, ANN201
    """The FMUs of a validated case, built into ``fmu_dir``."""
    return build_scenario_fmus(loaded_case.scenario, fmu_dir)
