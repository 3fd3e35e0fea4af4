"""benchmarks/main_job.py reads ``niswarm run --verbose``'s stage line, old and new (no timing)."""

from __future__ import annotations

import pytest
from bench_helpers import benchmark_module


@pytest.fixture(scope="module")
def bench():  # noqa: ANN201 - the benchmark script as a module
    return benchmark_module("main_job")


def test_stage_lines_old_and_new(bench) -> None:  # noqa: ANN001
    old = ("stage times: build 0.02 s, simulate 0.12 s, write 0.39 s, replay viser 1.52 s, "
           "replay meshcat 0.31 s, plots 2.51 s, report 1.74 s; replays and plots together 4.60 s")
    assert bench.parse_stages("x\n" + old + "\n") == {
        "build": 0.02, "simulate": 0.12, "write": 0.39, "replay viser": 1.52, "replay meshcat": 0.31,
        "plots": 2.51, "report": 1.74, "outputs together": 4.6}
    new = "stage times: imports 0.89 s, load 0.02 s, check 0.01 s, report 1.47 s; outputs together 7.07 s; total 9.32 s"
    assert bench.parse_stages(new) == {"imports": 0.89, "load": 0.02, "check": 0.01, "report": 1.47,
                                       "outputs together": 7.07, "total": 9.32}
    with pytest.raises(ValueError, match="no 'stage times:' line"):
        bench.parse_stages("nothing\n")


def test_table_has_medians_and_the_ratio(bench) -> None:  # noqa: ANN001
    m = bench.Measurement
    results = {"before": [m(10.0, 8.0, {"plots": 3.0}), m(12.0, 9.0, {"plots": 5.0}), m(11.0, 7.0, {"plots": 4.0})],
               "after": [m(5.0, 4.0, {"plots": 1.0, "imports": 0.5}), m(6.0, 5.0, {"plots": 2.0, "imports": 0.7})]}
    lines = bench._table(results)
    wall = next(line for line in lines if line.startswith("wall s")).split()
    assert wall[2:] == ["11.00", "5.50", "0.50"]  # medians 11 and 5.5, ratio 0.5
    imports = next(line for line in lines if line.startswith("imports")).split()
    assert imports[1:] == ["–", "0.60"]  # no "before" figure, no ratio
