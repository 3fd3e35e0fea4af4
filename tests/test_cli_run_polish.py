"""`niswarm run`'s summary names both wall times; Ctrl-C while the outputs are written
names each missing output and the command that writes it (issue 19 item 13)."""

from __future__ import annotations

from pathlib import Path

import pytest
from run_helpers import variant

from niswarm.orchestrator.cli import main


def _short(tmp_path: Path) -> Path:
    return variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 0.5",
                                              "t_start = 25.0": "t_start = 0.25"})


def test_the_summary_names_the_run_and_the_loop_wall_times(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert main(["run", str(_short(tmp_path)), "--out", str(tmp_path / "o"), "--plant", "double-integrator"]) == 0
    line = [x for x in capsys.readouterr().out.splitlines() if "real-time factor" in x][0]
    assert "50 steps (0.5 s simulated)" in line
    assert "wall (set-up and loop)" in line and "loop " in line and f"results in {tmp_path / 'o'}" in line


def test_ctrl_c_during_the_outputs_names_what_is_missing(tmp_path: Path, capsys: pytest.CaptureFixture,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from niswarm import viz

    def interrupted(*_args: object, **_kwargs: object) -> list:
        raise KeyboardInterrupt

    monkeypatch.setattr(viz.OutputPool, "write", interrupted)
    out = tmp_path / "o"
    code = main(["run", str(_short(tmp_path)), "--out", str(out), "--plant", "double-integrator",
                 "--plots", "--report", "--replay", "meshcat", "--jobs", "1"])
    err = capsys.readouterr().err
    assert code == 130
    assert (out / "run.json").is_file() and (out / "results.npz").is_file()
    assert f"missing {out / 'replay-meshcat.html'}: write it with `niswarm replay {out} --backend meshcat`" in err
    assert f"missing {out / 'plots'}: write it with `niswarm plot {out}`" in err
    assert f"missing {out / 'report.html'}: write it with `niswarm report {out}`" in err
