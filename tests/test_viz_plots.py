"""Figures: files exist and the drawn data equals the recording."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from viz_fixtures import quad_run  # noqa: F401

from niswarm.viz import (
    figure_eigenvalue_loci,
    figure_errors,
    figure_trajectories,
    figure_xi,
    load_recording,
    loci_frequencies,
    plot_eigenvalue_loci,
    plot_run,
)


def _line(fig, gid: str):
    lines = [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == gid]
    assert len(lines) == 1, gid
    return lines[0]


def test_plot_run_writes_png_and_svg(quad_run: Path, tmp_path: Path) -> None:
    paths = plot_run(load_recording(quad_run), tmp_path / "plots")
    assert sorted(p.name for p in paths) == sorted(
        f"{s}.{f}" for s in ("trajectories_xy", "xi_norm", "tracking_error") for f in ("png", "svg")
    )
    for p in paths:
        data = p.read_bytes()
        if p.suffix == ".png":
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        else:
            assert ET.fromstring(data).tag.endswith("svg")
    assert not list((tmp_path / "plots").glob("*.tmp"))  # atomic writes leave no temp files


def test_error_plot_draws_error_norms_on_log_axis(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    fig = figure_errors(rec)
    for i, name in enumerate(rec.agents):
        line = _line(fig, f"err:{name}")
        np.testing.assert_array_equal(line.get_xdata(), rec.t)
        # independent norm: sqrt of the explicit sum of squares; 1e-12 covers rounding order
        ref = np.sqrt(rec.e[:, i, 0] ** 2 + rec.e[:, i, 1] ** 2 + rec.e[:, i, 2] ** 2)
        np.testing.assert_allclose(line.get_ydata(), ref, rtol=0, atol=1e-12)
    assert fig.axes[0].get_yscale() == "log"
    assert _line(fig, "level:5 cm").get_ydata()[0] == 0.05
    assert _line(fig, "level:1 cm").get_ydata()[0] == 0.01


def test_xi_plot_draws_xi_norms(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    fig = figure_xi(rec)
    for i, name in enumerate(rec.agents):
        ref = np.sqrt(np.sum(rec.xi[:, i] ** 2, axis=-1))
        np.testing.assert_allclose(_line(fig, f"xi:{name}").get_ydata(), ref, rtol=0, atol=1e-12)


def test_trajectory_plot_draws_xy_markers_and_targets(quad_run: Path) -> None:
    rec = load_recording(quad_run)
    fig = figure_trajectories(rec)
    ax = fig.axes[0]
    for i, name in enumerate(rec.agents):
        line = _line(fig, f"traj:{name}")
        np.testing.assert_array_equal(line.get_xdata(), rec.y[:, i, 0])
        np.testing.assert_array_equal(line.get_ydata(), rec.y[:, i, 1])
    markers = {(ln.get_marker(), float(ln.get_xdata()[0]), float(ln.get_ydata()[0]))
               for ln in ax.get_lines() if len(ln.get_xdata()) == 1}
    for i in range(rec.m):
        assert ("o", rec.y[0, i, 0], rec.y[0, i, 1]) in markers
        assert ("^", rec.y[-1, i, 0], rec.y[-1, i, 1]) in markers
    for k, name in enumerate(rec.targets):
        assert ("*", rec.r[-1, k, 0], rec.r[-1, k, 1]) in markers
        np.testing.assert_array_equal(_line(fig, f"target:{name}").get_xdata(), rec.r[:, k, 0])


# Exp 1-like path-graph blocks with one pinned agent each, N(s) = -(s+1)/(s+10), σ = 20
BLOCKS = [np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]]), np.array([[2.0, -1.0], [-1.0, 1.0]])]
NUM, DEN, SIGMA = [-1.0, -1.0], [1.0, 10.0], 20.0


def test_loci_equal_eigenvalues_of_kron_product() -> None:
    fig = figure_eigenvalue_loci(blocks=BLOCKS, num=NUM, den=DEN, sigma=SIGMA, group_names=["alpha", "beta"])
    w = loci_frequencies()
    s = 1j * np.concatenate([-w[::-1], w])
    for name, block in zip(["alpha", "beta"], BLOCKS):
        drawn = np.stack([
            _line(fig, f"locus:{name}:{k}").get_xdata() + 1j * _line(fig, f"locus:{name}:{k}").get_ydata()
            for k in range(block.shape[0])
        ])
        for j in range(0, s.shape[0], 97):  # every 97th frequency: independent dense eig of L ⊗ N/s²
            g = (-(s[j] + 1.0) / (s[j] + 10.0)) / s[j] ** 2
            ref = np.sort_complex(np.linalg.eigvals(np.kron(block, np.array([[g]]))))
            got = np.sort_complex(drawn[:, j])
            np.testing.assert_allclose(got, ref, rtol=1e-10, atol=0)  # eig rounding, relative
        # Theorem 2: no locus touches the positive real axis (N SNI, N(0) < 0)
        right = drawn.real > 0
        assert np.min(np.abs(drawn.imag[right])) > 0.0
        crit = _line(fig, f"critical:{name}")
        assert crit.get_xdata()[0] == 1.0 / SIGMA and crit.get_ydata()[0] == 0.0


def test_plot_eigenvalue_loci_writes_files(tmp_path: Path) -> None:
    paths = plot_eigenvalue_loci(blocks=BLOCKS, num=NUM, den=DEN, sigma=SIGMA, out=tmp_path / "loci.png",
                                 group_names=["alpha", "beta"])
    assert [p.name for p in paths] == ["loci.png", "loci.svg"] and all(p.stat().st_size > 1000 for p in paths)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sigma": 0.0}, "'sigma' must be > 0"),
        ({"blocks": [np.ones((2, 3))]}, "'blocks\\[0\\]' must be a non-empty square"),
        ({"num": [1.0, 2.0, 3.0]}, "proper N\\(s\\)"),
    ],
)
def test_loci_input_errors(kwargs: dict, message: str) -> None:
    args = {"blocks": BLOCKS[:1], "num": NUM, "den": DEN, "sigma": SIGMA, "group_names": ["alpha"]} | kwargs
    with pytest.raises(ValueError, match=message):
        figure_eigenvalue_loci(**args)
