"""The radio between agents and base station: packet loss (Bernoulli, Gilbert-Elliott),
the last received value held, a lower report rate, counts in the metrics (issue 10)."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from link_helpers import assert_latency_margin, exp1_data, hold_runs, hover_square, run_di, sampled_loop
from run_helpers import SCENARIOS

from niswarm.models import laplacians
from niswarm.orchestrator import Measurement, loads_scenario, run_scenario, validate_scenario
from niswarm.orchestrator.scenario import scenario_topology
from niswarm.orchestrator.stages import GilbertElliottLoss, RadioLink


def _seen(data: dict, rec) -> np.ndarray:  # noqa: ANN001
    """(n, m, 3) positions the base station used, recovered from the recorded xi:
    xi = L_f (y_seen - h) + L_tau r."""
    lap = laplacians(scenario_topology(loads_scenario(data).scenario))
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    rhs = rec.xi - np.einsum("ik,nkd->nid", L_tau, rec.r)
    return np.einsum("ij,njd->nid", np.linalg.inv(L_f), rhs) + rec.h


def test_zero_loss_radio_is_bit_identical_to_no_radio() -> None:
    noise = {"position_noise_std": 0.1}
    base = run_di(exp1_data(measurement=noise))
    lossless = run_di(exp1_data(measurement=noise, radio={"loss": "bernoulli", "loss_probability": 0.0}))
    for field in ("y", "xi", "u", "e"):
        assert np.array_equal(getattr(base.recording, field), getattr(lossless.recording, field)), field
    def without_counts(metrics: dict) -> dict:
        out = {k: v for k, v in metrics.items() if k != "radio"}
        out["agents"] = {a: {k: v for k, v in f.items() if k != "packets_lost"}
                         for a, f in metrics["agents"].items()}
        out["groups"] = {g: {k: v for k, v in f.items() if k != "packets_lost"}
                         for g, f in metrics["groups"].items()}
        return out

    assert without_counts(lossless.metrics) == base.metrics
    assert lossless.metrics["radio"]["lost"] == 0 and lossless.metrics["radio"]["sent"] == 4 * 4000


def test_bernoulli_loss_rate_is_within_three_sigma_of_p() -> None:
    p = 0.2
    data = exp1_data(radio={"loss": "bernoulli", "loss_probability": p})
    result = run_di(data)
    radio = result.metrics["radio"]
    n = radio["sent"]
    assert n == 4 * 4000  # one report per agent per step after t0
    # the count of losses is Binomial(n, p): its std is sqrt(n p (1-p)) = 50.6 packets
    assert abs(radio["lost"] - n * p) < 3 * np.sqrt(n * p * (1 - p))
    # and what the base station used is, sample by sample, the new position or the held one
    seen, y = _seen(data, result.recording), result.recording.y
    held = np.all(np.abs(seen[1:] - seen[:-1]) < 1e-12, axis=2)
    fresh = np.all(np.abs(seen[1:] - y[1:]) < 1e-12, axis=2)
    assert np.all(held ^ fresh)
    assert held.sum() == radio["lost"]
    assert result.metrics["groups"]["A"]["packets_lost"] == radio["lost"]
    assert result.metrics["agents"]["cf2"]["packets_lost"] == radio["agents"]["cf2"]["lost"]
    # a fifth of the reports lost still settles the formation before the target moves
    assert np.linalg.norm(result.recording.e[(result.recording.t > 20) & (result.recording.t < 25)],
                          axis=2).max() < 0.01


def test_gilbert_elliott_bursts_hold_the_last_value_and_keep_the_noise_stream() -> None:
    noise = {"position_noise_std": 0.01}
    radio = {"loss": "gilbert-elliott", "p_good_to_bad": 0.02, "p_bad_to_good": 0.2}
    data = exp1_data(measurement=noise, radio=radio)
    result = run_di(data)
    seen, y = _seen(data, result.recording), result.recording.y
    # the noise-free, loss-free reference: what the noise alone makes at every step
    plain = exp1_data(measurement=noise)
    ref = run_di(plain)
    noise_at = _seen(plain, ref.recording) - ref.recording.y  # (n, m, 3) the noise stream
    stats = result.metrics["radio"]["agents"]
    for i, name in enumerate(result.recording.agents):
        # arrived: the same noise draw as without the radio; lost: the previous value held
        held, longest = hold_runs(seen[:, i], y[:, i] + noise_at[:, i])
        assert held == stats[name]["lost"] and longest == stats[name]["longest_burst"]
        assert longest >= 5  # bursts (mean length 1 / 0.2 = 5 packets), not isolated losses
    rate = GilbertElliottLoss(p_good_to_bad=0.02, p_bad_to_good=0.2).loss_rate
    assert rate == pytest.approx(0.02 / 0.22)


def test_lower_uplink_rate_holds_each_report_for_its_period() -> None:
    every = 4
    data = exp1_data(radio={"uplink_every": every})
    result = run_di(data)
    seen, y = _seen(data, result.recording), result.recording.y
    k = np.arange(y.shape[0])
    np.testing.assert_allclose(seen, y[every * (k // every)], rtol=0, atol=1e-12)
    assert result.metrics["radio"]["sent"] == 4 * 1000 and result.metrics["radio"]["lost"] == 0


def test_radio_link_holds_through_a_loss_burst_sample_by_sample() -> None:
    class Burst:  # packets 3..6 of agent 0 are lost
        def lost(self, rng: np.random.Generator, m: int) -> np.ndarray:
            self.k = getattr(self, "k", 0) + 1
            return np.array([3 <= self.k <= 6] + [False] * (m - 1))

    link = RadioLink(loss=Burst(), rng=np.random.default_rng(0))
    true = np.zeros((2, 3))
    out = []
    for k in range(10):
        measured = np.full((2, 3), float(k))
        out.append(link.measure(Measurement(k, 0.01 * k, true, measured)).copy())
    assert [row[0, 0] for row in out] == [0, 1, 2, 2, 2, 2, 2, 7, 8, 9]
    assert [row[1, 0] for row in out] == list(range(10))
    stats = link.statistics()
    assert stats.sent == (9, 9) and stats.lost == (4, 0) and stats.longest_burst == (4, 0)


def test_radio_fields_are_validated() -> None:
    bad = exp1_data(radio={"loss": "none", "loss_probability": 0.1})
    assert any("is used only by loss = 'bernoulli'" in p.message for p in validate_scenario(bad))
    certain = exp1_data(radio={"loss": "bernoulli", "loss_probability": 1.0})
    assert any(p.path == "radio.loss_probability" for p in validate_scenario(certain))
    never = exp1_data(radio={"loss": "gilbert-elliott", "p_good_to_bad": 0.0})
    assert any("no packet is ever lost" in p.message for p in validate_scenario(never))


def _hover_di(delay: int) -> dict:
    """exp1 with double integrators holding a fixed square around a static target."""
    return hover_square(exp1_data(measurement={"delay_steps": delay}), 60.0)


def test_latency_margin_and_growth_rate_are_the_delayed_loops_spectral_radius() -> None:
    from niswarm.models import delayed_spectral_radius, sampled_spectral_radius

    loop = sampled_loop(_hover_di(0))
    # no delay: the certificate's own sampled loop
    assert delayed_spectral_radius(**loop, delay_steps=0) == sampled_spectral_radius(**loop)
    assert_latency_margin(_hover_di, loop, d_max=9)  # 90 ms at 100 Hz for exp1


@pytest.mark.parametrize("name", ["exp1_hardware", "exp2_hardware"])
def test_hardware_scenarios_validate_and_run(name: str) -> None:
    data = tomllib.loads((SCENARIOS / f"{name}.toml").read_text())
    assert validate_scenario(data) == []
    data["simulation"]["duration"] = 1.0
    result = run_scenario(loads_scenario(data))
    assert result.completed, result.status
    radio = result.metrics["radio"]
    assert radio["sent"] == len(data["agents"]) * 100 and 0 <= radio["lost"] < radio["sent"]
