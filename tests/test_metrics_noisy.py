"""Metrics of noisy runs (issue 10 item 7): per group and per agent steady RMS and 95th
percentile of ‖e_i‖, the settle time of a moving-average error, command saturation time."""

from __future__ import annotations

import numpy as np
import pytest

from niswarm.orchestrator.results import MOVING_AVERAGE_S, CommandLimits, Recording, compute_metrics

DT = 0.01


def _recording(e_norm: np.ndarray, groups: list[int], u: np.ndarray | None = None) -> Recording:
    """A recording whose errors point along x with the given norms (n, m)."""
    n, m = e_norm.shape
    e = np.zeros((n, m, 3))
    e[:, :, 0] = e_norm
    zeros = np.zeros((n, m, 3))
    return Recording(source=None, title="synthetic", t=DT * np.arange(n),
                     agents=tuple(f"a{i}" for i in range(m)), groups=np.array(groups),
                     group_names=tuple(f"G{g}" for g in sorted(set(groups))), targets=("T",),
                     y=zeros, e=e, xi=zeros, u=zeros if u is None else u,
                     r=np.zeros((n, 1, 3)), h=zeros, c=zeros)


def test_steady_rms_and_95th_percentile_over_the_second_half() -> None:
    n = 202  # samples 0..201; the second half is samples 101..201 (101 samples)
    e = np.ones((n, 2))
    ramp = np.arange(101) / 100.0  # 0, 0.01, ..., 1 over the steady window
    e[101:, 0] = ramp
    e[101:, 1] = 0.5
    metrics = compute_metrics(_recording(e, [0, 1]))
    a0 = metrics["agents"]["a0"]["steady"][0]
    # the ramp: the mean of (k/100)^2 over k = 0..100 is (100*101*201/6) / (101 * 100^2);
    # the 95th percentile of 101 equally spaced values (linear interpolation) is 0.95
    assert a0["rms_e_norm_m"] == pytest.approx(np.sqrt(100 * 201 / 6 / 1e4), rel=1e-12)
    assert a0["p95_e_norm_m"] == pytest.approx(0.95, rel=1e-12)
    g1 = metrics["groups"]["G1"]["segments"][0]
    assert g1["steady_from_s"] == pytest.approx(1.01) and g1["rms_e_norm_m"] == pytest.approx(0.5)
    assert metrics["groups"]["G0"]["agents"] == ["a0"]


def test_moving_average_settle_time_against_a_direct_average() -> None:
    n = 1000
    rng = np.random.default_rng(1)
    e = np.abs(rng.normal(0.0, 0.03, (n, 3)))  # noise around 3 cm
    e[:400] += 1.0  # a large error until t = 4 s
    metrics = compute_metrics(_recording(e, [0, 0, 0]))
    settle = metrics["groups"]["G0"]["segments"][0]["ma_settle_time_s"]["0.05"]
    worst = e.max(axis=1)
    t = DT * np.arange(n)
    w = round(MOVING_AVERAGE_S / DT)
    ma = np.array([worst[max(0, k - w + 1):k + 1].mean() for k in range(n)])  # direct
    last_above = int(np.flatnonzero(ma >= 0.05)[-1])
    assert t[last_above] <= settle <= t[last_above + 1]
    assert 4.0 < settle < 4.0 + MOVING_AVERAGE_S + 0.05  # the window's lag, no more
    # the raw maximum never settles below 5 cm (its noise keeps crossing): the
    # moving average is what says the group has settled
    assert metrics["segments"][0]["settle_time_s"]["0.05"] is None


def test_saturation_time_counts_the_commands_the_inner_loop_clips() -> None:
    g, tilt = 9.81, np.radians(20.0)
    lim = CommandLimits(a_z_min=0.1 * g, a_z_max=2.0 * g, gravity=g, tilt_max=tilt)
    h_max = g * np.tan(tilt)  # 3.57 m/s² at hover thrust
    cases = np.array([[0.0, 0.0, 0.0], [0.99 * h_max, 0.0, 0.0], [1.01 * h_max, 0.0, 0.0],
                      [0.0, 0.0, 1.01 * g], [0.0, 0.0, -0.95 * g], [0.0, 0.0, 0.99 * g]])
    assert lim.saturated(cases).tolist() == [False, False, True, True, True, False]
    u = np.zeros((100, 1, 3))
    u[10:40, 0, 0] = 5.0  # 30 samples beyond the tilt limit
    metrics = compute_metrics(_recording(np.zeros((100, 1)), [0], u), limits=[lim])
    assert metrics["agents"]["a0"]["saturation_time_s"] == pytest.approx(30 * DT)
    assert metrics["groups"]["G0"]["saturation_time_s"] == pytest.approx(30 * DT)
    with pytest.raises(ValueError, match="one entry per agent"):
        compute_metrics(_recording(np.zeros((100, 1)), [0], u), limits=[])
