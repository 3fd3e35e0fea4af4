"""The certificate with the quadcopter's closed inner loop as the agent model.

The agent model P(s) = G(s) / (s (s + d)) per axis (``quadcopter_agent``) is checked
against a linearisation of the CasADi model, the sampled loop built on it against the
double-integrator loop it generalises, and its predictions against the co-simulation.
"""

from __future__ import annotations

import tomllib

import casadi as ca
import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.models import (
    QuadcopterParams,
    TransferFunction,
    certificate,
    delayed_spectral_radius,
    diagonal_blocks,
    largest_stable_delay,
    largest_stable_step,
    quadcopter_agent,
    quadcopter_model,
    sampled_spectral_radius,
)
from niswarm.orchestrator import certify, load_scenario, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology

N_PAPER = TransferFunction((-1.0, -1.0), (1.0, 10.0))
EXP1_EIGS = np.array([2.5 - np.sqrt(17.0) / 2.0, 2.0, 3.0, 2.5 + np.sqrt(17.0) / 2.0])
OFFSETS = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]


def _response(ss, w):
    """C (jw I - A)^-1 B + D at the angular frequencies w (rad/s)."""
    return np.array([(ss.C @ np.linalg.solve(1j * x * np.eye(ss.n_states) - ss.A, ss.B))[0, 0]
                     + ss.D[0, 0] for x in w])


@pytest.mark.parametrize("overrides", [{}, {"drag_xy": 0.0, "drag_z": 0.0, "mass": 0.032},
                                       {"motor_tau": 0.03, "att_p": 15.0, "att_rate_p": 150.0,
                                        "att_rate_d": 2.0}])
def test_agent_model_is_the_linearised_casadi_model(overrides: dict) -> None:
    params = QuadcopterParams().with_overrides(**overrides)
    model = quadcopter_model(params)
    x, u = ca.SX.sym("x", len(model.states)), ca.SX.sym("u", len(model.inputs))
    p = params.values()
    f = model.ode(x, u, p)
    x0 = np.asarray(model.init(p), float).ravel()
    A = np.asarray(ca.Function("A", [x, u], [ca.jacobian(f, x)])(x0, np.zeros(len(model.inputs))), float)
    B = np.asarray(ca.Function("B", [x, u], [ca.jacobian(f, u)])(x0, np.zeros(len(model.inputs))), float)
    w = np.logspace(-1, 2.5, 40)
    agent = quadcopter_agent(params)
    for axis, ss in ((0, agent.horizontal), (1, agent.horizontal), (2, agent.vertical)):
        # p_axis / a_cmd_axis of the linearisation about hover (17 body states; the IMU noise
        # states have zero derivative)
        lin = np.array([np.linalg.solve(1j * x_ * np.eye(A.shape[0]) - A, B[:, axis])[axis] for x_ in w])
        # 1e-9 relative: round-off of the two computations (measured ~1e-13)
        np.testing.assert_allclose(_response(ss, w), lin, rtol=1e-9, atol=0)


def test_double_integrator_agent_reproduces_the_default_loop() -> None:
    di = TransferFunction((1.0,), (1.0, 0.0, 0.0))
    for d in (0, 3, 9, 10):
        ref = delayed_spectral_radius(N_PAPER, sigma=20.0, eigenvalues=EXP1_EIGS, step=0.01,
                                      delay_steps=d)
        got = delayed_spectral_radius(N_PAPER, sigma=20.0, eigenvalues=EXP1_EIGS, step=0.01,
                                      delay_steps=d, agent=di)
        assert got == pytest.approx(ref, abs=1e-13)
    assert largest_stable_delay(N_PAPER, sigma=20.0, eigenvalues=EXP1_EIGS, step=0.01,
                                agent=di) == 9
    assert largest_stable_step(N_PAPER, sigma=20.0, eigenvalues=EXP1_EIGS, agent=di) == \
        pytest.approx(largest_stable_step(N_PAPER, sigma=20.0, eigenvalues=EXP1_EIGS), rel=1e-6)


def test_inner_loop_costs_latency_margin_and_drag_adds_damping() -> None:
    agent = quadcopter_agent()
    kw = {"sigma": 20.0, "eigenvalues": EXP1_EIGS, "step": 0.01}
    assert largest_stable_delay(N_PAPER, agent=agent.horizontal, **kw) == 2
    assert largest_stable_delay(N_PAPER, agent=agent.vertical, **kw) == 4
    no_drag = quadcopter_agent(QuadcopterParams().with_overrides(drag_xy=0.0, drag_z=0.0))
    # drag damps the velocity: every mode decays faster (rho 0.99404 vs 0.99563)
    assert sampled_spectral_radius(N_PAPER, agent=agent.horizontal, **kw) < \
        sampled_spectral_radius(N_PAPER, agent=no_drag.horizontal, **kw) - 1e-3
    # the old rule (all poles at 1/(3 tau)) with tau = 0.072 s leaves Exp 1 unstable
    slow = TransferFunction((4.63**3,), tuple(np.poly([-4.63] * 3)))
    slow_agent = TransferFunction(slow.num, tuple(np.polymul(slow.den, [1.0, 0.0, 0.0])))
    assert sampled_spectral_radius(N_PAPER, agent=slow_agent, **kw) > 1.0
    # drone-models' identified stock-firmware attitude loop 257.2/(s^2 + 20.2 s + 257.2) as
    # G (no drag): stable (rho 0.9975) but one step of latency is already unstable
    ident = TransferFunction((257.2,), (1.0, 20.2, 257.2, 0.0, 0.0))
    assert sampled_spectral_radius(N_PAPER, agent=ident, **kw) == pytest.approx(0.9975, abs=1e-4)
    assert largest_stable_delay(N_PAPER, agent=ident, **kw) == 0


def _hover(delay: int) -> dict:
    """exp1 with quadcopters starting 0.1-0.4 mm off a static square formation (small
    enough that the loop stays linear), latency ``delay`` steps, 40 s."""
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["measurement"] = {"delay_steps": delay}
    data["simulation"]["duration"] = 40.0
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": OFFSETS}
    pert = 1e-4 * np.array([[3, -2, 1], [-2, 1, 2], [1, 3, -2], [-2, -2, 1]])
    for agent, off, dp in zip(data["agents"], OFFSETS, pert):
        agent["position"] = [off[0] + dp[0], off[1] + dp[1], 1.0 + dp[2]]
    return data


def test_quadcopter_latency_margin_and_growth_rate_are_the_certificates() -> None:
    sc = loads_scenario(_hover(0)).scenario
    eigs = np.concatenate([np.linalg.eigvals(b) for b in diagonal_blocks(scenario_topology(sc))])
    n, h = scenario_realisation(sc), sc.simulation.communication_step
    horizontal = quadcopter_agent().horizontal
    d_max = largest_stable_delay(n, sigma=20.0, eigenvalues=eigs, step=h, agent=horizontal)
    assert d_max == 2
    for d in (d_max, d_max + 1):
        rho = delayed_spectral_radius(n, sigma=20.0, eigenvalues=eigs, step=h, delay_steps=d,
                                      agent=horizontal)
        result = run_scenario(loads_scenario(_hover(d), allow_unstable=True), allow_unstable=True)
        assert result.completed, result.status
        e = np.abs(result.recording.e[..., :2]).max(axis=(1, 2))  # horizontal error
        env = np.array([e[k:k + 500].max() for k in range(1000, e.size - 499, 500)])
        rate = np.polyfit(500.0 * np.arange(env.size), np.log(env), 1)[0]  # per step
        # measured -1.4359e-3 vs log rho -1.4366e-3 (d = 2), 7.457e-4 vs 7.492e-4 (d = 3)
        assert rate == pytest.approx(np.log(rho), rel=0.02), d
        assert (rate < 0) == (d == d_max)


def test_scenario_certificate_checks_the_quadcopter_agents() -> None:
    sc = load_scenario(SCENARIOS / "exp1.toml").scenario
    cert = certify(sc)
    assert [a.label for a in cert.agents] == ["quadcopter horizontal", "quadcopter vertical"]
    assert cert.ok and all(a.stable for a in cert.agents)
    assert [a.max_stable_delay for a in cert.agents] == [2, 4]
    assert cert.to_dict()["agents"][0]["max_stable_delay"] == 2
    # the same numbers as the direct call
    direct = certificate(controller=N_PAPER, sigma=20.0, topology=scenario_topology(sc),
                         step=0.01, agents=quadcopter_agent().items())
    assert direct.agents[0].sampled.spectral_radius == cert.agents[0].sampled.spectral_radius
    # a latency beyond the margin fails the certificate, naming the axis
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["measurement"] = {"delay_steps": 3}
    late = certify(loads_scenario(data, allow_unstable=True).scenario)
    assert not late.ok
    assert any("quadcopter horizontal: unstable with a latency of 3 steps" in p
               for p in late.problems())
    # double integrators: the certificate as before, no agent model
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["plant"] = {"model": "double-integrator"}
    assert certify(loads_scenario(data).scenario).agents == ()


def test_validation_refuses_a_step_the_inner_loop_cannot_take() -> None:
    from niswarm.orchestrator import validate_scenario

    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"]["communication_step"] = 0.05  # stable for 1/s^2 (up to 0.122 s)
    problems = validate_scenario(data)
    assert [p.path for p in problems] == ["simulation.communication_step"]
    assert "quadcopter horizontal inner-loop model" in problems[0].message
    assert "largest stable communication_step is 0.0388" in problems[0].message
    data["plant"] = {"model": "double-integrator"}
    assert validate_scenario(data) == []


def test_run_certifies_the_plant_it_flies(tmp_path) -> None:
    from run_helpers import variant

    from niswarm.orchestrator import PlantKind, ScenarioError

    path = variant(tmp_path, "exp1", replace={"communication_step = 0.01": "communication_step = 0.05",
                                              "duration = 40.0": "duration = 1.0"})
    with pytest.raises(ScenarioError, match="quadcopter horizontal inner-loop model"):
        run_scenario(path)
    # the same file with double integrators (stable up to h = 0.122 s) runs
    assert run_scenario(path, plant=PlantKind.DOUBLE_INTEGRATOR).completed


def test_inner_loop_polynomials_are_the_figures_transfer_functions() -> None:
    """The certificate's cheap polynomials are exactly (bit for bit) the ones the figures use,
    for the defaults and for a changed motor lag and gains."""
    from niswarm.models import inner_loop_figures, inner_loop_polynomials

    for params in (QuadcopterParams(), QuadcopterParams().with_overrides(motor_tau=0.05)):
        figures, polys = inner_loop_figures(params), inner_loop_polynomials(params)
        for axis in ("horizontal", "vertical", "yaw"):
            num, den = polys[axis]
            fig = getattr(figures, axis)
            assert (tuple(num), tuple(den)) == (fig.num, fig.den)


def test_loading_a_quadcopter_scenario_does_not_import_scipy_signal() -> None:
    """The certificate of a quadcopter scenario needs the inner loop's polynomials only:
    loading exp1.toml must not pay scipy.signal's ≈ 0.5 s import (the main job's load stage)."""
    import subprocess
    import sys

    code = ("import sys; from niswarm.orchestrator import load_scenario; "
            f"load_scenario({str(SCENARIOS / 'exp1.toml')!r}); "
            "print('scipy.signal' in sys.modules, 'scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
