"""``niswarm run --verbose`` prints the time of every stage; ``--jobs`` bounds the worker
processes that write the replays and plots (1: in this process)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from run_helpers import variant

from niswarm.orchestrator.cli import main


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_verbose_prints_every_stage(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    jobs: str) -> None:
    scenario = variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 2.0"})
    out = tmp_path / "run"
    code = main(["run", str(scenario), "--out", str(out), "--plant", "double-integrator",
                 "--replay", "meshcat", "--plots", "--quiet", "--verbose", "--jobs", jobs])
    assert code == 0
    text = capsys.readouterr().out
    line = next(x for x in text.splitlines() if x.startswith("stage times:"))
    names = re.findall(r"([a-z ]+?) (\d+\.\d\d) s", line.removeprefix("stage times:"))
    assert [n.strip(", ;") for n, _ in names] == [
        "imports", "load", "check", "build", "simulate", "write", "replay meshcat", "plots",
        "outputs together", "total"]
    assert (out / "replay-meshcat.html").stat().st_size > 100_000
    pngs = sorted(p.name for p in (out / "plots").glob("*.png"))
    assert pngs == ["eigenvalue_loci.png", "tracking_error.png", "trajectories_xy.png",
                    "xi_norm.png"]
    assert f"replay: {out / 'replay-meshcat.html'}" in text


def test_jobs_must_be_positive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["run", str(tmp_path / "x.toml"), "--jobs", "0"])
    assert "--jobs: must be an integer >= 1 (got '0')" in capsys.readouterr().err
