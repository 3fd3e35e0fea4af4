"""benchmarks/fmu_process.py runs (figures only; no timed assertion)."""

from __future__ import annotations

import math
from pathlib import Path

from bench_helpers import benchmark_module

from niswarm.fmus import build_all, plant_request
from niswarm.models import PlantKind


def test_per_call_figures_are_finite_and_positive(tmp_path: Path) -> None:
    bench = benchmark_module("fmu_process")
    plant = build_all([plant_request(PlantKind.DOUBLE_INTEGRATOR)], tmp_path / "fmus")[0].path
    work = tmp_path / "work"
    work.mkdir()
    figures = bench.measure_calls(plant, work, iterations=20)
    assert figures.calls == 60
    assert all(math.isfinite(x) and x > 0 for x in (figures.in_us, figures.out_us, figures.ratio))
