"""benchmarks/fmu_variants.py runs end to end (figures only; no timed assertion): every
build variant — each code-generation option, all, none, portable extra compiler flags —
gives the same bits, and so does the master's two-pass order of the same calls."""

from __future__ import annotations

import pytest
from bench_helpers import benchmark_module


def _module():  # noqa: ANN202 - the benchmark script as a module
    return benchmark_module("fmu_variants")


def test_every_variant_gives_the_same_bits(capsys: pytest.CaptureFixture[str]) -> None:
    bench = _module()
    assert bench.main(["--quick", "--rounds", "1", "--sizes", "3", "5"]) == 0
    out = capsys.readouterr().out
    rows = [line for line in out.splitlines()
            if line.startswith(("every option off", "cse ", "hoist_invariants", "inline_min_max",
                                "all "))]
    assert len(rows) == len(bench.CODEGEN_VARIANTS) + len(bench.FLAG_VARIANTS)
    assert all(row.split()[-1] == "same" for row in rows), out
    assert "bits: every output of every step the same for current and current in two passes" in out
    assert "bytes/agent" in out and "N=5" in out
