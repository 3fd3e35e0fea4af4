"""The command link (base station -> agent, ``[radio.downlink]``): lost commands held by
the agent, a latency in communication steps, counts in the metrics, the certificate's
delay (issue 10 item 3).

The plant's input is recovered from the recorded positions of double integrators started
at rest: with the command a_k held over [t_k, t_k+1), y_{k+1} - 2 y_k + y_{k-1} =
h²/2 (a_k + a_{k-1}) and y_1 - y_0 = h²/2 a_0, exactly (the FMU's integrator is exact
for a quadratic), so a_k follows by recursion from the positions alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from link_helpers import assert_latency_margin, exp1_data, hold_runs, hover_square, run_di, sampled_loop

from niswarm.orchestrator import (
    Execution,
    LoadedScenario,
    Measurement,
    PlantKind,
    Recorder,
    SystemStructure,
    build_scenario_fmus,
    loads_scenario,
    validate_scenario,
    with_plant,
)
from niswarm.orchestrator.scenario import certify
from niswarm.orchestrator.stages import BernoulliLoss, CommandDownlink

DI = PlantKind.DOUBLE_INTEGRATOR
_TOL = 1e-8  # [m/s²] the recursion's rounding (measured below 1e-10)


def _plant_input(y: np.ndarray, h: float) -> np.ndarray:
    """(n - 1, m, 3) the acceleration each plant applied over [t_k, t_k+1), from its
    (n, m, 3) positions (started at rest)."""
    a = np.zeros((y.shape[0] - 1, *y.shape[1:]))
    a[0] = 2.0 * (y[1] - y[0]) / h**2
    pair = 2.0 * (y[2:] - 2.0 * y[1:-1] + y[:-2]) / h**2  # a_k + a_{k-1}, k = 1 .. n-2
    for k in range(1, a.shape[0]):
        a[k] = pair[k - 1] - a[k - 1]
    return a


def test_ideal_downlink_is_not_inserted_and_the_run_is_bit_identical() -> None:
    base = run_di(exp1_data())
    ideal = run_di(exp1_data(radio={"downlink": {"loss": "bernoulli", "loss_probability": 0.0}}))
    # loss 'bernoulli' with p = 0 draws nothing and loses nothing: still inserted, still exact
    plain = run_di(exp1_data(radio={"downlink": {"delay_steps": 0}}))
    for field in ("y", "xi", "u", "e"):
        assert np.array_equal(getattr(base.recording, field), getattr(plain.recording, field)), field
        assert np.array_equal(getattr(base.recording, field), getattr(ideal.recording, field)), field
    assert plain.metrics == base.metrics and "downlink" not in plain.metrics
    assert plain.run_info["loop_path"] == base.run_info["loop_path"]
    assert ideal.run_info["loop_path"] == "c-block"  # the command link runs in C
    assert ideal.metrics["downlink"]["lost"] == 0 and ideal.metrics["downlink"]["sent"] == 4 * 4001


def test_bernoulli_loss_rate_and_every_lost_command_is_held_sample_by_sample() -> None:
    p = 0.2
    # position noise makes every command differ from the previous one: held and fresh differ
    data = exp1_data(measurement={"position_noise_std": 0.01},
                 radio={"downlink": {"loss": "bernoulli", "loss_probability": p}})
    result = run_di(data)
    link = result.metrics["downlink"]
    n = link["sent"]
    assert n == 4 * 4001  # a command per agent at every point k = 0 .. 4000
    # the count of losses is Binomial(n, p): its std is sqrt(n p (1-p)) = 50.6 commands
    assert abs(link["lost"] - n * p) < 3 * np.sqrt(n * p * (1 - p))
    rec = result.recording
    a = _plant_input(rec.y, data["simulation"]["communication_step"])
    u = rec.u[:-1]  # the controllers' output at k = 0 .. n-1
    for i, name in enumerate(rec.agents):
        # lost: exactly the last delivered command is applied (hover until the first)
        held, longest = hold_runs(a[:, i], u[:, i], start=0, unambiguous=True, atol=_TOL)
        stats = link["agents"][name]
        # the command of the last point (never applied: no step follows) is counted too
        assert 0 <= stats["lost"] - held <= 1
        assert longest <= stats["longest_burst"] <= longest + 1
        assert result.metrics["agents"][name]["commands_lost"] == stats["lost"]
    assert result.metrics["groups"]["A"]["commands_lost"] == link["lost"]


def test_gilbert_elliott_downlink_loses_in_bursts_and_keeps_the_uplink_stream() -> None:
    uplink = {"loss": "bernoulli", "loss_probability": 0.1}
    down = {"loss": "gilbert-elliott", "p_good_to_bad": 0.02, "p_bad_to_good": 0.2}
    only_up = run_di(exp1_data(radio=uplink))
    both = run_di(exp1_data(radio={**uplink, "downlink": down}))
    # the command link draws from its own stream: the uplink loses the same reports
    assert both.metrics["radio"] == only_up.metrics["radio"]
    link = both.metrics["downlink"]
    rate = 0.02 / 0.22  # stationary P(bad) with loss_bad = 1
    n = link["sent"]
    # a bursty count is over-dispersed: var = n r (1 - r) (1 + 2 (1 - p_gb - p_bg) / (p_gb + p_bg))
    corr = 1 + 2 * (1 - 0.22) / 0.22
    assert abs(link["lost"] - n * rate) < 3 * np.sqrt(n * rate * (1 - rate) * corr)
    assert min(s["longest_burst"] for s in link["agents"].values()) >= 5  # mean burst 5


def test_latency_applies_the_command_of_d_steps_ago() -> None:
    d = 3
    data = exp1_data(measurement={"position_noise_std": 0.01}, radio={"downlink": {"delay_steps": d}})
    result = run_di(data)
    rec = result.recording
    a = _plant_input(rec.y, data["simulation"]["communication_step"])
    np.testing.assert_allclose(a[:d], 0.0, rtol=0, atol=_TOL)  # hover until the first arrives
    np.testing.assert_allclose(a[d:], rec.u[:-1 - d], rtol=0, atol=_TOL)
    assert np.abs(rec.u[d:-1] - rec.u[:-1 - d]).max() > 1e-3  # the test tells the two apart
    # every command counts at the point it is sent, the last d (still in flight) included
    assert result.metrics["downlink"]["sent"] == 4 * 4001
    assert result.metrics["downlink"]["lost"] == 0


def test_command_downlink_holds_through_a_burst_behind_its_latency() -> None:
    class Burst:  # commands 3..5 sent to agent 0 (sent at k = 2, 3, 4) are lost
        def lost(self, rng: np.random.Generator, m: int) -> np.ndarray:
            self.k = getattr(self, "k", 0) + 1
            return np.array([3 <= self.k <= 5] + [False] * (m - 1))

    link = CommandDownlink(agents=2, loss=Burst(), delay_steps=2, rng=np.random.default_rng(0))
    out = [link.deliver(np.full((2, 3), float(k)))[:, 0].copy() for k in range(10)]
    # arrivals at k = 2.. carry the command of k - 2; those at k = 4, 5, 6 are lost
    assert [row[0] for row in out] == [0, 0, 0, 1, 1, 1, 1, 5, 6, 7]
    assert [row[1] for row in out] == [0, 0, 0, 1, 2, 3, 4, 5, 6, 7]
    stats = link.statistics()
    # every command counts at the point it is sent (the last two still in flight too)
    assert stats.sent == (10, 10) and stats.lost == (3, 0) and stats.longest_burst == (3, 0)
    with pytest.raises(ValueError, match="'delay_steps' must be >= 0"):
        CommandDownlink(agents=2, loss=None, delay_steps=-1, rng=np.random.default_rng(0))


def _hover_di(delay: int) -> dict:
    """exp1 with double integrators holding a fixed square around a static target, the
    commands ``delay`` steps late."""
    return hover_square(exp1_data(radio={"downlink": {"delay_steps": delay}}), 60.0)


def test_command_latency_margin_is_the_delayed_loops_spectral_radius() -> None:
    # a delay anywhere in the loop gives the same sampled loop: the uplink's certificate
    assert_latency_margin(_hover_di, sampled_loop(_hover_di(0)), d_max=9)


def test_certificate_counts_the_command_latency_with_the_report_latency() -> None:
    data = exp1_data(measurement={"delay_steps": 1}, radio={"downlink": {"delay_steps": 2}})
    same = exp1_data(measurement={"delay_steps": 3})
    cert, ref = (certify(loads_scenario(d, allow_unstable=True).scenario) for d in (data, same))
    assert cert.agents and all(a.delay_steps == 3 for a in cert.agents)
    assert [a.delayed_spectral_radius for a in cert.agents] == [a.delayed_spectral_radius for a in ref.agents]


def test_downlink_fields_are_validated() -> None:
    unused = exp1_data(radio={"downlink": {"loss": "none", "loss_probability": 0.1}})
    assert any(p.path == "radio.downlink.loss_probability" and "is used only by loss = 'bernoulli'"
               in p.message for p in validate_scenario(unused))
    never = exp1_data(radio={"downlink": {"loss": "gilbert-elliott", "p_good_to_bad": 0.0}})
    assert any(p.path == "radio.downlink.p_good_to_bad" for p in validate_scenario(never))
    late = exp1_data(radio={"downlink": {"delay_steps": 4000}})
    assert any(p.path == "radio.downlink.delay_steps" and "must be < the 4000" in p.message
               for p in validate_scenario(late))
    certain = exp1_data(radio={"downlink": {"loss": "bernoulli", "loss_probability": 1.0}})
    assert any(p.path.startswith("radio.downlink.loss_probability") for p in validate_scenario(certain))


def test_execution_writes_the_delivered_command_and_estimators_see_it(tmp_path: Path) -> None:
    data = exp1_data()
    data["simulation"]["duration"] = 2.0
    loaded = loads_scenario(data)
    sc = with_plant(loaded.scenario, DI)
    fmus = build_scenario_fmus(sc, tmp_path / "fmus")
    structure = SystemStructure.build(LoadedScenario(sc, loaded.source, loaded.text),
                                      plant_fmus={k: b.path for k, b in fmus.plants.items()},
                                      controller_fmu=fmus.controller.path)

    class Logged(CommandDownlink):  # what the link hands to the plants, point by point
        def __init__(self, **options: object) -> None:
            super().__init__(**options)
            self.sent: list[np.ndarray] = []

        def deliver(self, command: np.ndarray) -> np.ndarray:
            out = super().deliver(command)
            self.sent.append(out.copy())
            return out

    class Probe:  # a manipulator that keeps the command it is shown
        def __init__(self) -> None:
            self.seen: list[np.ndarray] = []

        def measure(self, point: Measurement) -> np.ndarray:
            self.seen.append(np.array(point.command))
            return point.measured

    link = Logged(agents=structure.m, loss=BernoulliLoss(p=0.3), delay_steps=1,
                  rng=np.random.default_rng(7))
    recorder = Recorder()
    (tmp_path / "work").mkdir()
    ex = Execution(structure, workdir=tmp_path / "work", observers=[recorder],
                   stages=[probe := Probe(), link])
    assert str(ex.run()) == "completed"
    assert ex.plan.reasons == ("stage Probe has no C kernel", "stage Logged has no C kernel")  # every one
    rec = recorder.recording()
    sent, seen = np.array(link.sent), np.array(probe.seen)
    assert sent.shape == seen.shape == (201, 4, 3)
    # the manipulators see the command the agents applied over the last step
    np.testing.assert_array_equal(seen[0], 0.0)
    np.testing.assert_array_equal(seen[1:], sent[:-1])
    # and the plants applied exactly it
    a = _plant_input(rec.y, sc.simulation.communication_step)
    np.testing.assert_allclose(a, sent[:-1], rtol=0, atol=_TOL)
    assert np.abs(sent[1:] - rec.u[:-1]).max() > 1e-3  # late and lossy, not the output


def test_decentralised_mode_refuses_a_command_link_by_name() -> None:
    data = exp1_data(communication={"mode": "decentralised"}, radio={"downlink": {"delay_steps": 2}})
    problems = validate_scenario(data)
    assert [p.path for p in problems if p.path.startswith("radio")] == ["radio.downlink"]
    assert any("each agent computes its own command on board" in p.message for p in problems)
    assert validate_scenario(exp1_data(communication={"mode": "decentralised"})) == []
