"""Reference solutions: the paper's experiments against issue 2's analytic figures."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.integrate import solve_ivp
from theory_cases import DURATION, N_PAPER, SIGMA, T_MOVE, Experiment, exp1, exp2

from niswarm.models import (
    ReferenceInputError,
    ReferenceSolution,
    continuous_reference,
    formation_weights,
    laplacians,
    peak,
    realise,
    sampled_reference,
    settle_time,
    tracking_error,
    worst_agent_error,
)

FINE = 1e-3  # evaluation grid [s]
TIMES = np.arange(round(DURATION / FINE) + 1) * FINE
CONTROLLER = realise(N_PAPER)


def run_continuous(exp: Experiment, times: np.ndarray = TIMES) -> ReferenceSolution:
    lap = laplacians(exp.topology)
    return continuous_reference(L_f=lap.L_f, L_tau=lap.L_tau, controller=CONTROLLER,
                                sigma=SIGMA, p0=exp.p0, v0=np.zeros_like(exp.p0),
                                formation=exp.formation, targets=exp.targets, times=times,
                                breakpoints=(T_MOVE,))


def run_sampled(exp: Experiment, step: float, duration: float = DURATION) -> ReferenceSolution:
    lap = laplacians(exp.topology)
    return sampled_reference(L_f=lap.L_f, L_tau=lap.L_tau, controller=CONTROLLER, sigma=SIGMA,
                             p0=exp.p0, v0=np.zeros_like(exp.p0), formation=exp.formation,
                             targets=exp.targets, step=step, n_steps=round(duration / step))


def worst_error(exp: Experiment, sol: ReferenceSolution) -> np.ndarray:
    h = np.stack([exp.formation(t) for t in sol.t])
    r = np.stack([exp.targets(t) for t in sol.t])
    return worst_agent_error(tracking_error(sol.y, h, r, formation_weights(exp.topology)))


@pytest.fixture(scope="module")
def exp1_continuous() -> ReferenceSolution:
    return run_continuous(exp1())


@pytest.fixture(scope="module")
def exp2_continuous() -> ReferenceSolution:
    return run_continuous(exp2())


# Issue 2's figures: settle times +-0.01 s, peaks given to 4 decimals (+-5e-5 m).
@pytest.mark.parametrize(("name", "t05", "t01", "peak_value", "peak_time"), [
    ("exp1", 4.294, 7.901, 0.0715, 26.29),
    ("exp2", 5.222, 10.761, 0.0638, None),
])
def test_tracking_figures_match_issue(name, t05, t01, peak_value, peak_time, request) -> None:
    exp = exp1() if name == "exp1" else exp2()
    sol = request.getfixturevalue(f"{name}_continuous")
    err = worst_error(exp, sol)
    static = sol.t < T_MOVE
    assert settle_time(sol.t[static], err[static], 0.05) == pytest.approx(t05, abs=0.01)
    assert settle_time(sol.t[static], err[static], 0.01) == pytest.approx(t01, abs=0.01)
    value, when = peak(sol.t[~static], err[~static])
    assert value == pytest.approx(peak_value, abs=5e-5)
    if peak_time is not None:
        assert when == pytest.approx(peak_time, abs=0.01)


def test_initial_command_is_direct_feedthrough(exp1_continuous) -> None:
    # x_c(0) = 0 and D = N(inf) = -1: u(0+) = -sigma xi(0); theory notes: |u| ~ 34 m/s^2.
    exp = exp1()
    lap = laplacians(exp.topology)
    xi0 = lap.L_f @ (exp.p0 - exp.formation(0.0)) + lap.L_tau @ exp.targets(0.0)
    np.testing.assert_allclose(exp1_continuous.xi[0], xi0, atol=1e-15)
    np.testing.assert_allclose(exp1_continuous.u[0], -SIGMA * xi0, atol=1e-13)
    assert np.max(np.linalg.norm(exp1_continuous.u[0], axis=1)) == pytest.approx(34, abs=0.5)


@pytest.mark.parametrize("bumpless", [False, True])
def test_continuous_matches_matrix_exponential_for_constant_inputs(bumpless) -> None:
    # Constant h = h(0) and static target: Z' = M Z + c solved with expm, M built here
    # by hand for the realisation x_c' = -10 x_c + xi, u = sigma (9 x_c - xi).
    # Bumpless start: x_c(0) = xi(0)/9 makes u(0) = 0.
    exp = exp1()
    lap = laplacians(exp.topology)
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    h0, r0 = exp.formation(0.0), exp.targets(0.0)
    m, eye, zero = 4, np.eye(4), np.zeros((4, 4))
    M = np.block([[zero, eye, zero], [-SIGMA * L_f, zero, 9 * SIGMA * eye], [L_f, zero, -10 * eye]])
    w = -L_f @ h0 + L_tau @ r0
    c = np.vstack([np.zeros((m, 3)), -SIGMA * w, w])
    xc0 = (L_f @ exp.p0 + w) / 9 if bumpless else np.zeros((m, 3))
    Z0 = np.vstack([exp.p0, np.zeros((m, 3)), xc0])
    times = np.array([0.0, 0.3, 1.0, 2.5, 5.0])
    sol = continuous_reference(L_f=L_f, L_tau=L_tau, controller=CONTROLLER, sigma=SIGMA,
                               p0=exp.p0, v0=np.zeros((m, 3)), formation=lambda t: h0,
                               targets=lambda t: r0, times=times, xc0=xc0[:, None, :])
    if bumpless:
        np.testing.assert_allclose(sol.u[0], 0.0, atol=1e-12)
    aug = np.zeros((3 * m + 3, 3 * m + 3))
    aug[:3 * m, :3 * m] = M
    aug[:3 * m, 3 * m:] = c
    for k, t in enumerate(times):
        E = sla.expm(aug * t)
        Z = E[:3 * m, :3 * m] @ Z0 + E[:3 * m, 3 * m:]
        # DOP853 at rtol 1e-11 over O(1) m states: 1e-9 m is ample.
        np.testing.assert_allclose(sol.y[k], Z[:m], atol=1e-9)
        np.testing.assert_allclose(sol.v[k], Z[m:2 * m], atol=1e-9)
        np.testing.assert_allclose(sol.xc[k, :, 0], Z[2 * m:], atol=1e-9)


def test_sampled_matches_stepwise_integration() -> None:
    # Independent: integrate p'' = u_k, x_c' = -10 x_c + xi_k over each step with
    # solve_ivp, inputs held; 30 steps of 10 ms of Exp 2 (time-varying h).
    exp, step, n = exp2(), 0.01, 30
    lap = laplacians(exp.topology)
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    sol = run_sampled(exp, step, duration=n * step)
    p, v, xc = exp.p0.copy(), np.zeros((6, 3)), np.zeros((6, 3))
    for k in range(n + 1):
        t = k * step
        np.testing.assert_allclose(sol.y[k], p, atol=1e-10)  # solver tolerance 1e-12
        np.testing.assert_allclose(sol.xc[k, :, 0], xc, atol=1e-10)
        xi = L_f @ (p - exp.formation(t)) + L_tau @ exp.targets(t)
        u = SIGMA * (9 * xc - xi)
        np.testing.assert_allclose(sol.u[k], u, atol=1e-8)

        def rhs(_t, z, u=u, xi=xi):
            pv, vv, cc = z.reshape(3, 6, 3)
            return np.concatenate([vv, np.broadcast_to(u, (6, 3)), -10 * cc + xi]).ravel()

        z = solve_ivp(rhs, (0.0, step), np.concatenate([p, v, xc]).ravel(), method="DOP853",
                      rtol=1e-12, atol=1e-13).y[:, -1]
        p, v, xc = (a.copy() for a in z.reshape(3, 6, 3))


def test_sampled_converges_at_first_order(exp1_continuous) -> None:
    # Theory notes: max error ~1.6e-3 m at h = 1 ms, ~1.7e-2 m at 10 ms (stated to
    # 2 digits: 5 %), halving h halves the error (ratio >= 1.8).
    exp = exp1()
    errors = {}
    for step in (0.001, 0.002, 0.004, 0.01):
        stride = round(step / FINE)
        sampled = run_sampled(exp, step)
        errors[step] = float(np.max(np.abs(sampled.y - exp1_continuous.y[::stride])))
    assert errors[0.001] == pytest.approx(1.6e-3, rel=0.05)
    assert errors[0.01] == pytest.approx(1.7e-2, rel=0.05)
    assert errors[0.002] / errors[0.001] >= 1.8
    assert errors[0.004] / errors[0.002] >= 1.8


def test_reference_rejects_bad_inputs() -> None:
    exp = exp1()
    lap = laplacians(exp.topology)
    common = dict(L_f=lap.L_f, L_tau=lap.L_tau, controller=CONTROLLER, formation=exp.formation,
                  targets=exp.targets)
    with pytest.raises(ReferenceInputError, match="'p0' must have shape"):
        sampled_reference(**common, sigma=SIGMA, p0=exp.p0[:3], v0=np.zeros((3, 3)),
                          step=0.01, n_steps=3)
    with pytest.raises(ReferenceInputError, match="'sigma' must be > 0"):
        sampled_reference(**common, sigma=0.0, p0=exp.p0, v0=np.zeros((4, 3)), step=0.01,
                          n_steps=3)
    with pytest.raises(ReferenceInputError, match="'step' must be > 0"):
        sampled_reference(**common, sigma=SIGMA, p0=exp.p0, v0=np.zeros((4, 3)), step=-0.01,
                          n_steps=3)
    with pytest.raises(ReferenceInputError, match="'xc0' must have shape"):
        sampled_reference(**common, sigma=SIGMA, p0=exp.p0, v0=np.zeros((4, 3)), step=0.01,
                          n_steps=3, xc0=np.zeros((4, 3)))
    with pytest.raises(ReferenceInputError, match="strictly increasing"):
        continuous_reference(**common, sigma=SIGMA, p0=exp.p0, v0=np.zeros((4, 3)),
                             times=np.array([0.0, 1.0, 1.0]))
