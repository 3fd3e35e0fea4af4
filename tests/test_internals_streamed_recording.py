"""A run with a folder streams its recording to disk in chunks (issue 22 item 4): the
arrays, results.npz, results.csv and metrics.json are those of the in-memory path, bit for
bit — checked here with chunks of a few dozen rows, so that every chunk boundary, the
pairwise sums and the percentiles' selection from files are exercised."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from run_helpers import StopAt, variant

from niswarm.orchestrator import LoopPath, PlantKind, load_scenario, run_scenario
from niswarm.orchestrator.master import _observers
from niswarm.orchestrator.results import Recording, _chunked_metrics, _series, write_csv
from niswarm.orchestrator.results._series import Series

ROOT = Path(__file__).resolve().parents[1]
FIELDS = ("t", "y", "e", "xi", "u", "r", "h", "c", "q", "thrust", "failed_at")


@pytest.fixture
def small_chunks(monkeypatch: pytest.MonkeyPatch) -> None:
    """Chunks of 37 Exp 1 rows, metrics read 101 rows at a time, windows over 300 values
    reduced from their files."""
    monkeypatch.setattr(_observers, "_SPOOL_BYTES", 37 * 8 * (1 + 4 * 20 + 3))
    monkeypatch.setattr(_chunked_metrics, "_ROWS", 101)
    monkeypatch.setattr(_series, "_LIMIT", 300)


def _same_arrays(a: Recording, b: Recording) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name
    assert (a.agents, a.group_names, a.targets) == (b.agents, b.group_names, b.targets)


def _dumps(metrics: object) -> str:
    return json.dumps(metrics, sort_keys=False, allow_nan=True)


def _compare(streamed: object, memory: object, out: Path) -> None:
    """The streamed run (folder ``out``) against the in-memory one."""
    assert streamed.status == memory.status
    _same_arrays(streamed.recording, memory.recording)
    assert _dumps(streamed.metrics) == _dumps(memory.metrics)
    with np.load(out / "results.npz", allow_pickle=False) as npz:
        for name in FIELDS:
            ref = getattr(memory.recording, name)
            assert (name in npz.files) == (ref is not None), name
            if ref is not None:
                assert np.array_equal(npz[name], ref, equal_nan=True), name
    if (out / "results.csv").is_file():
        write_csv(out / "memory.csv", memory.recording)
        assert (out / "results.csv").read_bytes() == (out / "memory.csv").read_bytes()
    assert not (out / ".recording").exists()  # the spool is not published


# ~2-6 s each on a loaded machine: every shipped feature that changes the recording
# (quadcopters' attitude and thrust, failures' η changes and failed_at, noise, links)
@pytest.mark.parametrize("name", ["exp1", "exp2_failure", "exp2_hardware", "exp1_decentralised"])
def test_shipped_scenarios_stream_the_in_memory_bits(tmp_path: Path, small_chunks: None, name: str) -> None:
    loaded = load_scenario(ROOT / "scenarios" / f"{name}.toml")
    streamed = run_scenario(loaded, out_dir=tmp_path / "run")
    memory = run_scenario(loaded)
    assert streamed.recording.n == memory.recording.n == 4001
    _compare(streamed, memory, tmp_path / "run")


@pytest.mark.parametrize("loop", [LoopPath.PYTHON, None])
def test_an_interrupted_streamed_run_saves_the_points_it_names(tmp_path: Path, small_chunks: None,
                                                                loop: LoopPath | None) -> None:
    """Stopped mid-chunk: steps_completed and the saved rows agree, as in memory; the
    last segment (cut short) gives the same figures."""
    sc = load_scenario(variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 30.0"}))
    kw = {"plant": PlantKind.DOUBLE_INTEGRATOR, "loop": loop}
    streamed = run_scenario(sc, out_dir=tmp_path / "run", observers=[StopAt(2790, blocks=True)], **kw)
    memory = run_scenario(sc, observers=[StopAt(2790, blocks=True)], **kw)
    assert streamed.status.kind.value == "interrupted"
    assert streamed.recording.n == streamed.status.steps_completed + 1
    _compare(streamed, memory, tmp_path / "run")


def test_record_every_streams_the_same_rows(tmp_path: Path, small_chunks: None) -> None:
    sc = load_scenario(variant(tmp_path, "exp1", replace={"plots = false": "plots = false\nrecord_every = 4"}))
    kw = {"plant": PlantKind.DOUBLE_INTEGRATOR}
    streamed = run_scenario(sc, out_dir=tmp_path / "run", **kw)
    memory = run_scenario(sc, **kw)
    assert streamed.recording.n == 1001
    _compare(streamed, memory, tmp_path / "run")


@pytest.mark.parametrize("kind", ["uniform", "ties", "zeros", "inf"])
def test_series_reduce_to_numpys_bits(tmp_path: Path, kind: str) -> None:
    """RMS (numpy's pairwise sum) and the 95th percentile (linear) of a series reduced 128
    values at a time equal numpy's on the whole array, for 200 random lengths."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 2500))
        x = rng.random(n) * 10.0 ** rng.uniform(-3, 3)
        if kind == "ties":
            x = np.round(x, 1)
        elif kind == "zeros":
            x[rng.random(n) < 0.6] = 0.0
        elif kind == "inf":
            x[rng.random(n) < 0.01] = np.inf
        series = Series(tmp_path / "s.f8", limit=128)
        for part in np.array_split(x, 7):
            series.append(part)
        with np.errstate(invalid="ignore", over="ignore"):
            expected = (float(np.sqrt(np.mean(x**2))), float(np.percentile(x, 95.0)))
            got = (series.rms(), series.p95())
        assert np.array_equal(got, expected, equal_nan=True), (n, got, expected)


@pytest.mark.parametrize("rows", [1, 7, 5000])
def test_chunked_metrics_equal_compute_metrics_on_a_synthetic_run(tmp_path: Path, rows: int) -> None:
    """Errors that cross the thresholds often, two events, a failed agent, saturation and
    windows longer than the in-memory limit: compute_metrics_chunked gives the dict
    compute_metrics gives, for reads of 1 row (every boundary), 7 rows and all at once."""
    from niswarm.orchestrator.results import (
        CommandLimits,
        RecordingSpool,
        SpooledRecording,
        compute_metrics,
        compute_metrics_chunked,
    )

    rng = np.random.default_rng(11)
    n, m = 1201, 4
    t = np.arange(n) * 0.01
    e = 0.05 * rng.standard_normal((n, m, 3)) * np.exp(-t)[:, None, None] + 0.003 * rng.standard_normal((n, m, 3))
    xi, u = rng.standard_normal((n, m, 3)), 3.0 * rng.standard_normal((n, m, 3))
    zeros = np.zeros((n, m, 3))
    spool = RecordingSpool(tmp_path / "spool", {"t": (), **{k: (m, 3) for k in ("y", "e", "xi", "u", "h", "c")},
                                                "r": (1, 3)})
    for s in range(0, n, 100):
        sl = slice(s, s + 100)
        spool.append({"t": t[sl], "y": zeros[sl], "e": e[sl], "xi": xi[sl], "u": u[sl], "h": zeros[sl],
                      "c": zeros[sl], "r": np.zeros((len(t[sl]), 1, 3))})
    spool.close()
    groups = np.array([0, 0, 1, 1])
    failed_at = np.array([np.nan, 7.0, np.nan, np.nan])
    spooled = SpooledRecording(spool, "synthetic", ("a", "b", "c", "d"), groups, ("G", "H"), ("T",), failed_at,
                               ("t", "y", "e", "xi", "u", "r", "h", "c"))
    lim = CommandLimits(a_z_min=5.0, a_z_max=15.0, gravity=9.81, tilt_max=0.5)
    args = {"events": [4.0, 9.5], "limits": [lim, lim, None, lim], "failed_at": {"b": 7.0}}
    expected = compute_metrics(spooled.mapped(), **args)
    got = compute_metrics_chunked(spooled, scratch=tmp_path / "scratch", rows=rows, limit=128, **args)
    assert _dumps(got) == _dumps(expected)
    assert got["agents"]["b"]["failed_at_s"] == 7.0 and got["groups"]["G"]["agents_remaining"] == ["a"]
