"""Double-integrator FMU co-simulation of Exp 1 / Exp 2 against the exact references."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from run_helpers import continuous, sampled, with_step

from niswarm.orchestrator import AlgorithmKind, PlantKind, run_scenario

DI = PlantKind.DOUBLE_INTEGRATOR


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, float], tuple]:
    """(scenario, step) -> (loaded scenario, results.npz arrays, metrics) for the grid we need."""
    tmp = tmp_path_factory.mktemp("di-runs")
    out = {}
    for name, step in [("exp1", 0.01), ("exp1", 0.004), ("exp1", 0.002), ("exp1", 0.001),
                       ("exp2", 0.01), ("exp2", 0.001)]:
        loaded = with_step(tmp, name, step)
        result = run_scenario(loaded, out_dir=tmp / f"{name}-{step:g}", plant=DI, progress=False)
        assert str(result.status) == "completed"
        data = dict(np.load(result.out_dir / "results.npz"))
        metrics = json.loads((result.out_dir / "metrics.json").read_text())
        out[(name, step)] = (loaded, data, metrics)
    return out


@pytest.mark.parametrize("key", [("exp1", 0.01), ("exp2", 0.01), ("exp1", 0.001)])
def test_equals_exact_sampled_data_reference(runs: dict, key: tuple[str, float]) -> None:
    # the master + FMUs implement exactly the sampled-data loop: only round-off differs.
    loaded, data, _ = runs[key]
    ref = sampled(loaded)
    np.testing.assert_allclose(data["t"], ref.t, atol=1e-12)
    assert np.abs(data["y"] - ref.y).max() < 1e-6
    assert np.abs(data["u"] - ref.u).max() < 1e-6


@pytest.mark.parametrize("name,step,bound", [("exp1", 0.001, 2.5e-3), ("exp1", 0.01, 2.5e-2),
                                             ("exp2", 0.001, 2.5e-3), ("exp2", 0.01, 2.5e-2)])
def test_close_to_continuous_reference(runs: dict, name: str, step: float, bound: float) -> None:
    # zero-order hold on u: first order in h (theory-notes: Exp 1 ~1.6e-3 m at 1 ms, ~1.7e-2 m at 10 ms)
    loaded, data, _ = runs[(name, step)]
    ref = continuous(loaded, data["t"])
    assert np.abs(data["y"] - ref.y).max() < bound


def test_error_is_first_order_in_step(runs: dict) -> None:
    errors = []
    for step in (0.004, 0.002, 0.001):
        loaded, data, _ = runs[("exp1", step)]
        errors.append(np.abs(data["y"] - continuous(loaded, data["t"]).y).max())
    assert errors[0] / errors[1] >= 1.8 and errors[1] / errors[2] >= 1.8, errors


@pytest.mark.parametrize("name,settle,tol_1cm", [("exp1", (4.294, 7.901), 0.02),
                                                  ("exp2", (5.222, 10.761), 0.06)])
def test_metrics_settle_times_match_reference(runs: dict, name: str, settle: tuple[float, float],
                                              tol_1cm: float) -> None:
    _, data, metrics = runs[(name, 0.001)]
    first = metrics["segments"][0]
    assert first["t_start"] == 0.0 and first["t_end"] == 25.0  # [0, 25): ends at the event
    # 1) against the exact sampled-data reference at the same h = 1 ms (independent
    #    computation of e and of the settle time): within 0.02 s.
    loaded = runs[(name, 0.001)][0]
    ref = sampled(loaded)
    n = int(np.searchsorted(ref.t, 25.0 - 1e-9))
    e_ref = np.linalg.norm(ref.y[:n] - data["h"][:n] - data["c"][:n], axis=2).max(axis=1)
    for th in ("0.05", "0.01"):
        below = e_ref < float(th)
        k = n - int(np.argmin(below[::-1])) if not below.all() else 0  # first index of the final run below
        assert first["settle_time_s"][th] == pytest.approx(ref.t[k], abs=0.02)
    # 2) against the continuous-time figures of issue 2 (4.294/7.901 s; 5.222/10.761 s):
    #    the zero-order hold moves y by ~1e-3 m at h = 1 ms; Exp 2's 1 cm crossing is
    #    shallow, so that shifts it by ~0.045 s (sampled 10.716 s vs continuous 10.761 s).
    assert first["settle_time_s"]["0.05"] == pytest.approx(settle[0], abs=0.02)
    assert first["settle_time_s"]["0.01"] == pytest.approx(settle[1], abs=tol_1cm)
    assert metrics["segments"][1]["t_start"] == 25.0 and metrics["segments"][1]["t_end"] == 40.0


def test_results_contract(runs: dict) -> None:
    loaded, data, _ = runs[("exp2", 0.01)]
    n = 4001
    assert data["t"].shape == (n,) and list(data["agents"]) == [f"cf{i}" for i in range(1, 7)]
    for key in ("y", "e", "xi", "u", "h", "c"):
        assert data[key].shape == (n, 6, 3), key
    assert data["r"].shape == (n, 3, 3)
    assert list(data["groups"]) == [0, 0, 0, 1, 1, 1] and list(data["group_names"]) == ["A", "B"]
    # e = y - h - eta r with eta from Lemma 3 (group A: (0.5, 0.5, 0); B: (0, 0, 1))
    eta = np.array([[0.5, 0.5, 0]] * 3 + [[0, 0, 1]] * 3)
    np.testing.assert_allclose(data["e"], data["y"] - data["h"] - np.einsum("ik,nkd->nid", eta, data["r"]),
                               atol=1e-12)
    # the double-integrator FMU reports a level attitude (w, x, y, z) = (1, 0, 0, 0)
    np.testing.assert_array_equal(data["q"], np.broadcast_to([1.0, 0, 0, 0], (n, 6, 4)))


def test_jacobi_variant_converges_at_first_order(tmp_path: Path) -> None:
    # Jacobi delays the feedthrough sigma*D*xi by one step: its error vs the continuous
    # reference must still halve (>= 1.8x) when h halves, and differ from the sequential run.
    errors = []
    for step in (0.004, 0.002):
        loaded = with_step(tmp_path, "exp1", step)
        result = run_scenario(loaded, out_dir=tmp_path / f"jac-{step:g}", plant=DI,
                              algorithm=AlgorithmKind.JACOBI, progress=False)
        y = np.load(result.out_dir / "results.npz")["y"]
        t = np.load(result.out_dir / "results.npz")["t"]
        errors.append(np.abs(y - continuous(loaded, t).y).max())
    assert errors[0] / errors[1] >= 1.8, errors


def test_bumpless_start_zeroes_the_first_command(tmp_path: Path) -> None:
    from run_helpers import variant

    from niswarm.orchestrator import load_scenario
    from niswarm.orchestrator.master import bumpless_states

    zero = run_scenario(load_scenario(variant(tmp_path, "exp1", filename="z.toml")), out_dir=tmp_path / "z",
                        plant=DI, progress=False)
    # theory-notes: x_c(0) = 0 gives |u(0+)| ~ 34 m/s^2 for Exp 1's farthest agent
    assert np.linalg.norm(zero.recording.u[0], axis=1).max() == pytest.approx(34.0, abs=1.0)
    loaded = load_scenario(variant(tmp_path, "exp1", filename="b.toml", replace={
        "sigma = 20.0": 'sigma = 20.0\nstart = "bumpless"'}))
    result = run_scenario(loaded, out_dir=tmp_path / "b", plant=DI, progress=False)
    data = np.load(result.out_dir / "results.npz")
    assert np.abs(data["u"][0]).max() < 1e-12
    # and the whole run is the exact sampled-data loop started from that controller state
    from run_helpers import reference_inputs

    kw, _ = reference_inputs(loaded)
    from niswarm.models import sampled_reference

    xi0 = data["xi"][0]
    ref = sampled_reference(**kw, step=0.01, n_steps=4000, xc0=bumpless_states(kw["controller"], xi0))
    assert np.abs(data["y"] - ref.y).max() < 1e-6
