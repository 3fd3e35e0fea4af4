"""``write_run_outputs`` (the main job's replays, plots and report, in parallel with the work
shared) writes what the separate commands write (issue 13).

Reference: ``write_plots``, ``write_replays`` and ``report_html`` called one by one on a copy
of the same run.  Deterministic files must be byte-identical (the PNGs; the report outside
its embedded replay; the report's inline SVGs, which matplotlib writes with a fixed hash
salt).  meshcat's pages carry fresh object UUIDs on every call, so there the check is that
the report embeds exactly the meshcat file written beside it (the page handed over).
"""

from __future__ import annotations

import html
import re
import shutil
from pathlib import Path

import pytest
from run_helpers import variant

from niswarm.orchestrator import PlantKind, run_scenario
from niswarm.viz import Backend, OutputKind, report_html, write_plots, write_run_outputs

_IFRAME = re.compile(r'<iframe class="replay" id="replay-frame" title="3D replay" srcdoc="([^"]*)"></iframe>')


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("outputs")
    scenario = variant(tmp, "exp2", replace={"duration = 40.0": "duration = 3.0"})
    result = run_scenario(scenario, out_dir=tmp / "run", plant=PlantKind.DOUBLE_INTEGRATOR)
    assert result.completed
    return tmp / "run"


def _copy(run_dir: Path, to: Path) -> Path:
    to.mkdir()
    for name in ("results.npz", "run.json", "metrics.json"):
        shutil.copy(run_dir / name, to / name)
    return to


def _split(page: str) -> tuple[str, str]:
    """(the page with the iframe's srcdoc emptied, the embedded page)."""
    match = _IFRAME.search(page)
    assert match is not None
    return page[:match.start(1)] + page[match.end(1):], html.unescape(match.group(1))


def test_outputs_equal_the_separate_commands(run_dir: Path, tmp_path: Path) -> None:
    """Two workers (``--jobs 1`` runs the same job functions in this process: the CLI
    stage test covers it)."""
    mine = _copy(run_dir, tmp_path / "mine")
    done = write_run_outputs(mine, replays=[Backend.MESHCAT, Backend.VISER], plots=True, report=True,
                             jobs=2, fps=10.0)
    assert [d.kind for d in done] == [OutputKind.REPLAY_MESHCAT, OutputKind.REPLAY_VISER, OutputKind.PLOTS,
                                      OutputKind.REPORT]
    assert all(d.seconds > 0.0 for d in done)

    ref = _copy(run_dir, tmp_path / "ref")
    ref_plots = write_plots(ref)
    mine_plots = [p for d in done if d.kind is OutputKind.PLOTS for p in d.paths]
    assert [p.name for p in mine_plots] == [p.name for p in ref_plots]
    for a, b in zip(mine_plots, ref_plots):
        if a.suffix == ".png":
            assert a.read_bytes() == b.read_bytes(), a.name

    page, embedded = _split((mine / "report.html").read_text(encoding="utf-8"))
    ref_page, ref_embedded = _split(report_html(ref, fps=10.0))
    assert page == ref_page  # every section, every inline SVG, the page data
    meshcat = (mine / "replay-meshcat.html").read_text(encoding="utf-8")
    bridge_at = embedded.rindex("<script>", 0, embedded.rindex("</body>"))
    assert embedded[:bridge_at] + embedded[embedded.rindex("</body>"):] == meshcat
    assert embedded[bridge_at:] == ref_embedded[ref_embedded.rindex("<script>", 0, ref_embedded.rindex("</body>")):]
    assert (mine / "replay-viser.html").stat().st_size > 800_000


def test_report_alone_builds_its_own_figures_and_replay(run_dir: Path, tmp_path: Path) -> None:
    mine = _copy(run_dir, tmp_path / "alone")
    done = write_run_outputs(mine, report=True, jobs=2, fps=10.0)
    assert [(d.kind, [p.name for p in d.paths]) for d in done] == [(OutputKind.REPORT, ["report.html"])]
    page, embedded = _split((mine / "report.html").read_text(encoding="utf-8"))
    ref_page, _ = _split(report_html(run_dir, fps=10.0))
    assert page == ref_page and "<body>" in embedded
    assert not (mine / "plots").exists() and not (mine / "replay-meshcat.html").exists()


def test_bad_arguments_are_refused(run_dir: Path) -> None:
    with pytest.raises(TypeError, match="'replays' must hold Backend members"):
        write_run_outputs(run_dir, replays=["viser"])  # type: ignore[list-item]
    with pytest.raises(ValueError, match="'jobs' must be >= 1"):
        write_run_outputs(run_dir, plots=True, jobs=0)
    with pytest.raises(ValueError, match=r"'fps' must be in \(0, 50\]"):
        write_run_outputs(run_dir, plots=True, fps=60.0)
