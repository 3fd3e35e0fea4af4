"""benchmarks/fmu_process.py runs (figures only; no timed assertion)."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

from niswarm.fmus import build_all, plant_request
from niswarm.models import PlantKind

ROOT = Path(__file__).resolve().parents[1]


def test_per_call_figures_are_finite_and_positive(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("fmu_process", ROOT / "benchmarks" / "fmu_process.py")
    bench = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = bench  # dataclasses resolve their module by name
    spec.loader.exec_module(bench)
    plant = build_all([plant_request(PlantKind.DOUBLE_INTEGRATOR)], tmp_path / "fmus")[0].path
    work = tmp_path / "work"
    work.mkdir()
    figures = bench.measure_calls(plant, work, iterations=20)
    assert figures.calls == 60
    assert all(math.isfinite(x) and x > 0 for x in (figures.in_us, figures.out_us, figures.ratio))
