"""Decentralised mode (issue 10 item 6): each agent computes its own xi_i from its own
position and its neighbours' messages, with loss and latency per directed link."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from link_helpers import hold_runs, hover_square
from run_helpers import SCENARIOS

from niswarm.models import (
    decentralised_loop_matrix,
    decentralised_spectral_radius,
    delayed_spectral_radius,
    laplacians,
    largest_stable_delay,
    largest_stable_link_latency,
    sampled_spectral_radius,
)
from niswarm.orchestrator import PlantKind, loads_scenario, run_scenario, validate_scenario
from niswarm.orchestrator.master import AlgorithmKind
from niswarm.orchestrator.scenario import certify, scenario_realisation, scenario_topology
from niswarm.orchestrator.stages import BernoulliLoss, Channel, LinkNetwork, link_generator

DI = PlantKind.DOUBLE_INTEGRATOR


def _scenario(name: str = "exp1", **sections: dict) -> dict:
    data = tomllib.loads((SCENARIOS / f"{name}.toml").read_text())
    data.update(sections)
    return data


def _decentral(link: dict | None = None, links: list | None = None, name: str = "exp1") -> dict:
    return _scenario(name, communication={"mode": "decentralised", "link": link or {},
                                          "links": links or []})


def _run(data: dict, plant: PlantKind | None = DI, **kw):  # noqa: ANN003, ANN202
    # the run certifies the plant it flies (run_scenario checks the switched scenario)
    result = run_scenario(loads_scenario(data, allow_unstable=plant is not None), plant=plant, **kw)
    assert result.completed, result.status
    return result


def _laplacians(data: dict) -> tuple[np.ndarray, np.ndarray]:
    lap = laplacians(scenario_topology(loads_scenario(data, allow_unstable=True).scenario))
    return lap.L_f.toarray(), lap.L_tau.toarray()


def _received(data: dict, rec, sink: str, source: str) -> np.ndarray:  # noqa: ANN001
    """(n, 3) the message from ``source`` that ``sink`` used at every point, recovered
    from its recorded xi when every other link of ``sink`` is ideal (no noise: the own
    position is the true one):  xi_i = sum_j L_f[i, j] z_j + b_i."""
    L_f, L_tau = _laplacians(data)
    i, j = rec.agents.index(sink), rec.agents.index(source)
    b = np.einsum("k,nkd->nd", L_tau[i], rec.r) - np.einsum("k,nkd->nd", L_f[i], rec.h)
    others = np.einsum("k,nkd->nd", np.delete(L_f[i], j), np.delete(rec.y, j, axis=1))
    return (rec.xi[:, i] - b - others) / L_f[i, j]


# --------------------------------------------------------------------------- ideal links
@pytest.mark.parametrize("name", ["exp1", "exp2"])
def test_ideal_links_equal_the_base_station_run(name: str) -> None:
    base = _run(_scenario(name))
    dec = _run(_decentral(name=name))
    assert dec.run_info["communication_mode"] == "decentralised"
    assert base.run_info["communication_mode"] == "base-station"
    assert dec.run_info["loop_path"] == "c-block"  # the links run in C
    for field in ("y", "xi", "u"):
        diff = np.abs(getattr(base.recording, field) - getattr(dec.recording, field)).max()
        assert diff <= 1e-12, field  # measured: 0 (each row summed in L_f @ y's CSR order)
    links = dec.metrics["links"]
    n_links = np.count_nonzero(_laplacians(_scenario(name))[0] - np.diag(np.diag(_laplacians(_scenario(name))[0])))
    assert len(links["links"]) == n_links and links["lost"] == 0
    assert links["sent"] == n_links * (base.recording.t.size - 1)


def test_ideal_links_equal_the_base_station_run_under_jacobi() -> None:
    """Under the Jacobi algorithm xi(t_k) is computed from the positions of t_{k-1}: the
    messages then carry those, and ideal links still give the base station's run."""
    base = _run(_scenario("exp1"), algorithm=AlgorithmKind.JACOBI)
    dec = _run(_decentral(), algorithm=AlgorithmKind.JACOBI)
    for field in ("y", "xi", "u"):
        assert np.abs(getattr(base.recording, field) - getattr(dec.recording, field)).max() <= 1e-12


def test_ideal_links_equal_the_base_station_run_with_quadcopters() -> None:
    data = _scenario("exp1")
    data["simulation"]["duration"] = 3.0
    base = _run(data, plant=PlantKind.QUADCOPTER)
    dec = _run(_decentral() | {"simulation": data["simulation"]}, plant=PlantKind.QUADCOPTER)
    for field in ("y", "xi", "u"):
        assert np.abs(getattr(base.recording, field) - getattr(dec.recording, field)).max() <= 1e-12


def test_the_on_board_chain_stays_on_board() -> None:
    """Noise and estimator are the agent's own fix/estimate: with ideal links the
    decentralised run equals the base-station run with the same noise stream."""
    chain = {"measurement": {"position_noise_std": 0.05},
             "estimator": {"kind": "command-kalman", "acceleration_psd": 0.01}}
    data = _scenario("exp1", **chain)
    data["simulation"]["duration"] = 5.0
    base = _run(data)
    dec = _run(_decentral() | chain | {"simulation": data["simulation"]})
    assert np.abs(base.recording.xi - dec.recording.xi).max() <= 1e-12
    assert np.abs(base.recording.y - dec.recording.y).max() <= 1e-12


# --------------------------------------------------------------------------- loss
def test_bernoulli_link_loss_rate_is_within_three_sigma_of_p() -> None:
    p = 0.2
    result = _run(_decentral({"loss": "bernoulli", "loss_probability": p}))
    links = result.metrics["links"]
    n = links["sent"]
    assert n == 8 * 4000  # 8 directed links of the ring, one message per step after t0
    assert abs(links["lost"] - n * p) < 3 * np.sqrt(n * p * (1 - p))  # sigma = 71.6 messages
    for name, link in links["links"].items():  # each link alone: 4 sigma (8 links)
        assert abs(link["lost"] - link["sent"] * p) < 4 * np.sqrt(link["sent"] * p * (1 - p)), name
    for agent, incoming in links["agents"].items():
        assert incoming["lost"] == sum(v["lost"] for k, v in links["links"].items()
                                       if k.endswith(f"->{agent}"))
        assert result.metrics["agents"][agent]["packets_lost"] == incoming["lost"]
    assert result.metrics["groups"]["A"]["packets_lost"] == links["lost"]
    e = result.recording.e[(result.recording.t > 20) & (result.recording.t < 25)]
    assert np.linalg.norm(e, axis=2).max() < 0.01  # a fifth of the messages lost still settles


def test_a_loss_burst_holds_the_last_message_of_that_link_sample_by_sample() -> None:
    ge = {"source": "cf2", "sink": "cf1", "loss": "gilbert-elliott",
          "p_good_to_bad": 0.02, "p_bad_to_good": 0.2}
    data = _decentral(links=[ge])
    result = _run(data)
    rec = result.recording
    z = _received(data, rec, "cf1", "cf2")
    y2 = rec.y[:, rec.agents.index("cf2")]
    held, longest = hold_runs(z, y2)  # lost: exactly the previous message is held
    link = result.metrics["links"]["links"]["cf2->cf1"]
    assert held == link["lost"] > 0 and longest == link["longest_burst"] >= 5
    assert result.metrics["links"]["lost"] == link["lost"]  # every other link is ideal


def test_a_link_latency_delivers_the_value_of_d_steps_ago() -> None:
    d = 7
    data = _decentral(links=[{"source": "cf4", "sink": "cf1", "latency_steps": d}])
    rec = _run(data).recording
    z = _received(data, rec, "cf1", "cf4")
    y4 = rec.y[:, rec.agents.index("cf4")]
    expected = np.concatenate([np.repeat(y4[:1], d, axis=0), y4[:-d]])
    np.testing.assert_allclose(z, expected, rtol=0, atol=1e-12)


def test_broadcast_period_holds_each_message_for_its_period() -> None:
    every = 4
    data = _decentral(links=[{"source": "cf2", "sink": "cf3", "broadcast_every": every}])
    result = _run(data)
    rec = result.recording
    z = _received(data, rec, "cf3", "cf2")
    k = np.arange(z.shape[0])
    np.testing.assert_allclose(z, rec.y[every * (k // every), rec.agents.index("cf2")],
                               rtol=0, atol=1e-12)
    assert result.metrics["links"]["links"]["cf2->cf3"]["sent"] == 4000 // every


# --------------------------------------------------------------------------- the network itself
def _ring(loss: dict[tuple[int, int], float], seed: int = 3, latency: dict | None = None,
          extra: bool = False) -> LinkNetwork:
    """A 3-agent ring (links both ways), Bernoulli losses per link; ``extra``: a fourth
    agent listening to agent 0."""
    m = 4 if extra else 3
    L = np.zeros((m, m))
    pairs = [(0, 1), (1, 0), (1, 2), (2, 1), (2, 0), (0, 2)] + ([(0, 3)] if extra else [])
    for j, i in pairs:
        L[i, j] = -1.0
    L += np.diag(-L.sum(axis=1) + 1.0)
    names = [f"a{i}" for i in range(m)]
    channels = {(j, i): Channel(loss=BernoulliLoss(p=loss.get((j, i), 0.3)),
                                latency=(latency or {}).get((j, i), 0), every=1,
                                rng=link_generator(seed, names[j], names[i]))
                for j, i in pairs}
    import scipy.sparse as sp
    return LinkNetwork(L_f=sp.csr_array(L), channels=channels, names=names)


def _drive(net: LinkNetwork, n: int, m: int) -> np.ndarray:
    """(n, n_links, 3) the messages held at every point, positions y_i(k) = 100 i + k."""
    out = np.zeros((n, m, 3))
    received = []
    for k in range(n):
        own = (100.0 * np.arange(m)[:, None] + k) * np.ones((1, 3))
        net.compute(k, own, np.zeros((m, 3)), out=out[k])
        received.append(net.received.copy())
    return np.array(received)


def test_each_link_draws_from_its_own_stream() -> None:
    n = 2000
    base = _drive(_ring({}), n, 3)
    changed = _drive(_ring({(1, 2): 0.7}), n, 3)  # only the link a1 -> a2 changes
    grown = _drive(_ring({}, extra=True), n, 4)   # an agent and a link more
    links = _ring({}).links
    moved = links.index(("a1", "a2"))
    for n_l, link in enumerate(links):
        same = np.array_equal(base[:, n_l], changed[:, n_l])
        assert same == (n_l != moved), link
        assert np.array_equal(base[:, n_l], grown[:, _ring({}, extra=True).links.index(link)]), link
    # the draws are the link's own generator's uniforms: arrived <=> u >= p, from k = 1
    for n_l, (src, dst) in enumerate(links):
        u = link_generator(3, src, dst).random(n - 1)
        source = int(src[1:])
        fresh = base[1:, n_l, 0] == 100.0 * source + np.arange(1, n)
        assert np.array_equal(fresh, u >= 0.3), (src, dst)


def test_per_link_latencies_and_hold_in_the_network() -> None:
    net = _ring({(0, 1): 0.0}, latency={(0, 1): 3, (2, 0): 1})
    got = _drive(net, 50, 3)
    l01, l20 = net.links.index(("a0", "a1")), net.links.index(("a2", "a0"))
    # a0 -> a1 is loss-free (p = 0) with latency 3: y_0(k - 3), y_0(0) before
    np.testing.assert_array_equal(got[:, l01, 0], np.maximum(np.arange(50) - 3, 0) + 0.0)
    # a2 -> a0 loses (p = 0.3), latency 1: every value is an earlier y_2, never newer
    # than k - 1, and it only moves forward
    sent = got[:, l20, 0] - 200.0
    assert np.all(sent <= np.maximum(np.arange(50) - 1, 0)) and np.all(np.diff(sent) >= 0)
    stats = net.statistics()
    assert stats.lost[l01] == 0 and stats.sent[l01] == 49


# --------------------------------------------------------------------------- certificate
def _hover(delay: int) -> dict:
    return hover_square(_decentral({"latency_steps": delay}), 50.0)


def test_uniform_link_latency_certificate_and_growth_rate() -> None:
    sc = loads_scenario(_hover(0)).scenario
    N, sigma, h = scenario_realisation(sc), sc.controller.sigma, sc.simulation.communication_step
    L_f, _ = _laplacians(_hover(0))
    eigs = np.linalg.eigvals(L_f)
    # no latency: the certificate's sampled loop (the whole loop has the modes' spectra)
    assert decentralised_spectral_radius(N, sigma=sigma, L_f=L_f, step=h, delay_steps=0) == \
        pytest.approx(sampled_spectral_radius(N, sigma=sigma, eigenvalues=eigs, step=h), abs=1e-12)
    # the base station diverges beyond 9 steps; agents whose own position is undelayed
    # stay stable far beyond (scanned up to 400 steps offline: docs/realism.md)
    assert largest_stable_delay(N, sigma=sigma, eigenvalues=eigs, step=h) == 9
    assert largest_stable_link_latency(N, sigma=sigma, L_f=L_f, step=h, max_delay=40) is None
    for d in (100, 200):
        assert decentralised_spectral_radius(N, sigma=sigma, L_f=L_f, step=h, delay_steps=d) < 1.0
    for d in (20, 50):  # measured: 0.9 % and 0.3 % from log rho (rho = 0.99508, 0.99921)
        rho_link = decentralised_spectral_radius(N, sigma=sigma, L_f=L_f, step=h, delay_steps=d)
        assert rho_link < 1.0 <= delayed_spectral_radius(N, sigma=sigma, eigenvalues=eigs,
                                                         step=h, delay_steps=d)
        e = np.abs(_run(_hover(d)).recording.e).max(axis=(1, 2))
        env = np.array([e[k:k + 500].max() for k in range(1000, 4500, 500)])  # [10, 45) s
        rate = np.median(np.diff(np.log(env))) / 500  # per communication step
        assert rate == pytest.approx(np.log(rho_link), rel=0.05), d


# --------------------------------------------------------------------------- validation
def test_communication_fields_are_validated_with_locations() -> None:
    def problems(data: dict) -> list[str]:
        return [f"{p.path}: {p.message}" for p in validate_scenario(data)]

    assert problems(_decentral({"loss": "bernoulli", "loss_probability": 0.1},
                               [{"source": "cf1", "sink": "cf2", "latency_steps": 2}])) == []
    base = _scenario("exp1", communication={"link": {"latency_steps": 2}})
    assert any(p.startswith("communication.link: is used only by mode = 'decentralised'")
               for p in problems(base))
    radio = _decentral() | {"radio": {"loss": "bernoulli", "loss_probability": 0.1},
                            "measurement": {"delay_steps": 2}}
    found = problems(radio)
    assert any(p.startswith("radio: is the link to the base station") for p in found)
    assert any(p.startswith("measurement.delay_steps: is the base station's latency") for p in found)
    wrong = _decentral({"loss": "none", "loss_probability": 0.1},
                       [{"source": "cf1", "sink": "cf3"}, {"source": "cf1", "sink": "cf9"},
                        {"source": "cf1", "sink": "cf2", "p_bad_to_good": 0.5},
                        {"source": "cf2", "sink": "cf1"}, {"source": "cf2", "sink": "cf1"},
                        {"source": "cf4", "sink": "cf1", "latency_steps": 4000}])
    found = problems(wrong)
    assert "communication.link.loss_probability: is used only by loss = 'bernoulli' (got loss = 'none')" in found
    assert any(p.startswith("communication.links[0]: cf1 -> cf3 is not a link of the graph") for p in found)
    assert "communication.links[1].sink: unknown agent 'cf9'" in found
    assert any(p.startswith("communication.links[2].p_bad_to_good: is used only by loss = "
                            "'gilbert-elliott'") for p in found)
    assert any(p.startswith("communication.links[4]: duplicate link cf2 -> cf1") for p in found)
    assert "communication.links[5].latency_steps: must be < the 4000 communication steps of the run (got 4000)" in found
    inherited = problems(_decentral({"loss": "none", "loss_probability": 0.1},
                                    [{"source": "cf1", "sink": "cf2", "latency_steps": 1}]))
    assert inherited == ["communication.link.loss_probability: is used only by loss = "
                         "'bernoulli' (got loss = 'none')"]  # once, where it is written
    bad_mode = _scenario("exp1", communication={"mode": "mesh"})
    assert any(p.startswith("communication.mode: 'mode' must be one of") for p in problems(bad_mode))


def test_an_override_inherits_the_default_link_unless_it_sets_the_loss_model() -> None:
    comm = loads_scenario(_decentral(
        {"loss": "bernoulli", "loss_probability": 0.1, "latency_steps": 3},
        [{"source": "cf1", "sink": "cf2", "loss_probability": 0.4},
         {"source": "cf2", "sink": "cf1", "loss": "gilbert-elliott", "p_good_to_bad": 0.1}])
    ).scenario.communication
    a, b = (comm.settings(o) for o in comm.links)
    assert (a.loss.value, a.loss_probability, a.latency_steps) == ("bernoulli", 0.4, 3)
    assert (b.loss.value, b.loss_probability, b.p_good_to_bad, b.latency_steps) == \
        ("gilbert-elliott", 0.0, 0.1, 3)



def test_the_certificate_notes_the_uniform_link_latency_radius() -> None:
    # exp1's quadcopters: unstable beyond 7 steps of link latency (the certificate's verdict)
    notes = certify(loads_scenario(_decentral({"latency_steps": 20}), allow_unstable=True).scenario).notes
    sc = loads_scenario(_decentral()).scenario
    rho = decentralised_spectral_radius(scenario_realisation(sc), sigma=sc.controller.sigma,
                                        L_f=_laplacians(_decentral())[0], step=0.01, delay_steps=20)
    assert any("every link 20 step(s) late (own positions undelayed): spectral radius" in n
               and "(UNSTABLE; " in n and f"double integrator {rho:.6f}" in n for n in notes), notes
    mixed = _decentral({"latency_steps": 2}, [{"source": "cf1", "sink": "cf2", "latency_steps": 3}])
    assert any("link latencies up to 3 step(s) (own positions undelayed): spectral radius" in n
               for n in certify(loads_scenario(mixed).scenario).notes)
    assert not any("decentralised" in n for n in certify(loads_scenario(_scenario()).scenario).notes)


def test_the_shipped_decentralised_scenario_validates_and_runs() -> None:
    data = tomllib.loads((SCENARIOS / "exp1_decentralised.toml").read_text())
    assert validate_scenario(data) == []
    data["simulation"]["duration"] = 1.0
    result = run_scenario(loads_scenario(data))
    assert result.completed, result.status
    links = result.metrics["links"]
    assert links["sent"] == 8 * 100 and 0 <= links["lost"] < links["sent"]
    assert result.run_info["communication_mode"] == "decentralised" and "radio" not in result.metrics


def test_the_network_switches_to_a_smaller_graph_keeping_every_links_state() -> None:
    """E.g. a failed agent removed from the graph: its links stop, the others go on."""
    import scipy.sparse as sp

    full = np.array([[2.0, -1.0, -1.0], [-1.0, 3.0, -1.0], [-1.0, -1.0, 2.0]])
    without_2 = np.array([[1.0, -1.0, 0.0], [-1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    names = ["a0", "a1", "a2"]
    channels = {(j, i): Channel(loss=None, latency=2, every=1, rng=link_generator(0, names[j], names[i]))
                for i in range(3) for j in range(3) if i != j}
    net = LinkNetwork(L_f=sp.csr_array(full), channels=channels, names=names)
    out, b = np.zeros((3, 3)), np.full((3, 3), 0.5)
    history = []
    for k in range(12):
        if k == 6:
            net.use_graph(sp.csr_array(without_2))
        own = (10.0 * np.arange(3)[:, None] + k) * np.ones((1, 3))
        history.append(own)
        net.compute(k, own, b, out=out)
        late = history[max(k - 2, 0)]  # every message 2 steps late
        L = full if k < 6 else without_2
        expected = np.diag(L)[:, None] * own + (L - np.diag(np.diag(L))) @ late + b
        np.testing.assert_allclose(out, expected, rtol=0, atol=1e-12)
    stats = dict(zip(net.links, net.statistics().sent))
    assert stats[("a0", "a1")] == stats[("a1", "a0")] == 11  # sent at k = 1 .. 11
    assert all(stats[p] == 5 for p in net.links if "a2" in p)  # k = 1 .. 5, then removed
    with pytest.raises(ValueError, match="without a channel"):
        net.use_graph(sp.csr_array(np.ones((4, 4))))


def test_export_refuses_the_decentralised_mode() -> None:
    from niswarm.orchestrator.export import unexportable

    assert unexportable(loads_scenario(_scenario()).scenario) == []
    reasons = unexportable(loads_scenario(_decentral()).scenario)
    assert len(reasons) == 1 and reasons[0].startswith("communication.mode = decentralised")


def test_the_co_simulation_is_the_certificates_linear_loop_with_per_link_latencies() -> None:
    """Double integrators hovering: the tracking error of the co-simulation is, point by
    point, M^k x_0 of the certificate's loop matrix with every link's own latency."""
    data = _hover(20)
    data["simulation"]["duration"] = 10.0
    data["communication"]["links"] = [{"source": "cf2", "sink": "cf1", "latency_steps": 60},
                                      {"source": "cf4", "sink": "cf3", "latency_steps": 35}]
    sc = loads_scenario(data, allow_unstable=True).scenario  # quadcopters: unstable; the run flies DI
    rec = _run(data).recording
    idx = {name: i for i, name in enumerate(rec.agents)}
    latency = np.full((4, 4), 20)
    latency[idx["cf1"], idx["cf2"]], latency[idx["cf3"], idx["cf4"]] = 60, 35
    N = scenario_realisation(sc)
    M = decentralised_loop_matrix(N, sigma=sc.controller.sigma, L_f=_laplacians(data)[0],
                                  step=sc.simulation.communication_step, delay_steps=latency)
    nc = N.A.shape[0]
    for axis in range(3):  # x_0 = (e_0, v = 0, x_c = 0, the history: e_0 held)
        e0 = rec.e[0, :, axis]
        x = np.concatenate([e0, np.zeros(4 * (1 + nc)), np.tile(e0, 60)])
        predicted = np.empty((rec.t.size, 4))
        for k in range(rec.t.size):
            predicted[k], x = x[:4], M @ x
        # measured: 3e-15 m
        np.testing.assert_allclose(rec.e[:, :, axis], predicted, rtol=0, atol=1e-12)


def test_vectorised_bernoulli_links_are_the_per_call_reference_bit_for_bit() -> None:
    """Bernoulli links draw their uniforms in blocks; a loss process that is not a
    BernoulliLoss takes the per-message call path (the reference): same messages."""
    import scipy.sparse as sp

    class PerCall:  # the rule of BernoulliLoss, through the per-call path
        def __init__(self, p: float) -> None:
            self.p = p

        def lost(self, rng: np.random.Generator, m: int) -> np.ndarray:
            return rng.random(m) < self.p

    L = np.array([[2.0, -1.0, -1.0], [-1.0, 2.0, -1.0], [-1.0, -1.0, 2.0]])
    names = ["a0", "a1", "a2"]

    def network(make) -> LinkNetwork:  # noqa: ANN001
        return LinkNetwork(L_f=sp.csr_array(L), names=names, channels={
            (j, i): Channel(loss=make(0.1 + 0.2 * i), latency=j, every=1 + (i + j) % 3,
                            rng=link_generator(7, names[j], names[i]))
            for i in range(3) for j in range(3) if i != j})

    fast, reference = network(lambda p: BernoulliLoss(p=p)), network(PerCall)
    a, b = np.zeros((3, 3)), np.zeros((3, 3))
    for k in range(1000):  # several blocks of 128 draws per link
        own = (np.arange(3)[:, None] + 0.001 * k) * np.ones((1, 3))
        fast.compute(k, own, np.zeros((3, 3)), out=a)
        reference.compute(k, own, np.zeros((3, 3)), out=b)
        assert np.array_equal(a, b) and np.array_equal(fast.received, reference.received), k
    assert fast.statistics() == reference.statistics() and sum(fast.statistics().lost) > 100
