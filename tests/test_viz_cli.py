"""replay / plot subcommands and write_replays, through the niswarm command line."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import quad_run  # noqa: F401

from niswarm.orchestrator.cli import main
from niswarm.viz import Backend, write_replays


def _run(argv: list[str]) -> int:
    return main(argv)


@pytest.fixture()
def run_dir(quad_run: Path, tmp_path: Path) -> Path:
    d = tmp_path / "run"
    d.mkdir()
    for name in ("results.npz", "run.json"):
        shutil.copy(quad_run / name, d / name)
    return d


def test_replay_meshcat_default_and_out(run_dir: Path, tmp_path: Path, capsys) -> None:
    assert _run(["replay", str(run_dir), "--backend", "meshcat", "--fps", "10"]) == 0
    assert (run_dir / "replay-meshcat.html").stat().st_size > 850_000  # the inlined viewer alone is ~850 kB
    out = tmp_path / "x" / "mine.html"
    assert _run(["replay", str(run_dir), "--backend", "meshcat", "--out", str(out)]) == 0
    assert out.is_file() and "replay:" in capsys.readouterr().out


def test_plot_writes_into_dir_plots(run_dir: Path) -> None:
    assert _run(["plot", str(run_dir)]) == 0
    assert {p.name for p in (run_dir / "plots").iterdir()} >= {"tracking_error.png", "tracking_error.svg"}


def test_missing_results_exit_2_with_message(tmp_path: Path, capsys) -> None:
    assert _run(["replay", str(tmp_path), "--backend", "meshcat"]) == 2
    assert f"no results.npz in {tmp_path}" in capsys.readouterr().err


def test_fps_out_of_range_is_an_argparse_error(run_dir: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        _run(["replay", str(run_dir), "--fps", "60"])
    assert exc.value.code == 2 and "'--fps' must be in (0, 50] (got 60)" in capsys.readouterr().err


def test_write_replays_both_backends(run_dir: Path) -> None:
    paths = write_replays(run_dir, [Backend.MESHCAT, Backend.VISER, Backend.MESHCAT], fps=10.0)
    assert [p.name for p in paths] == ["replay-meshcat.html", "replay-viser.html"]  # duplicates once
    assert all(p.stat().st_size > 800_000 for p in paths)
    assert [b.value for b in Backend] == ["viser", "meshcat"] and Backend("viser") is Backend.VISER
    with pytest.raises(TypeError, match="'backends' must hold Backend members"):
        write_replays(run_dir, ["viser"])  # type: ignore[list-item]
    assert np.load(run_dir / "results.npz")["t"].shape == (4001,)  # input untouched
