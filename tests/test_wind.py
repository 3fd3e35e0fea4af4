"""Wind: a constant mean plus seeded Dryden turbulence, felt through the plants' drag
(issue 10 item 5)."""

from __future__ import annotations

import tomllib

import casadi as ca
import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.models import PlantKind, laplacians, plant_spec
from niswarm.orchestrator import loads_scenario, run_scenario, validate_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology
from niswarm.orchestrator.stages import DrydenTurbulence, dryden_filter

DI = PlantKind.DOUBLE_INTEGRATOR
DRAG = {"drag_xy": 0.4, "drag_z": 0.25}  # [1/s]
MEAN = (1.5, -0.5, 0.3)  # [m/s]


def _hover(**sections: dict) -> dict:
    """exp1 with double integrators at a fixed square around a static target: every
    settled error is the wind's."""
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"]["duration"] = 60.0
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": [
        [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]}
    data["plant"] = {"model": "double-integrator", "parameters": DRAG}
    data.update(sections)
    return data


def _dc_offset(data: dict) -> np.ndarray:
    """(m, 3) steady error from the closed loop's DC gain: plant from the model's own
    linearisation (x' = A_p x + B_a a_cmd + B_w wind), controller u = sigma N(s) xi from
    the scenario's realisation of N, xi = L_f e; e_ss = -C (A_cl)^-1 B_cl wind."""
    sc = loads_scenario(data).scenario
    model = plant_spec(DI).model()
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", len(model.inputs))
    pv = [sc.plant.parameters.get(v.name, v.start) for v in model.parameters]
    jac_x = np.asarray(ca.Function("f", [x, u], [ca.jacobian(model.ode(x, u, pv), x)])(0, 0))
    jac_u = np.asarray(ca.Function("f", [x, u], [ca.jacobian(model.ode(x, u, pv), u)])(0, 0))
    L_f = laplacians(scenario_topology(sc)).L_f.toarray()
    N, sigma, m = scenario_realisation(sc), sc.controller.sigma, L_f.shape[0]
    nc = N.A.shape[0]
    offsets = np.zeros((m, 3))
    for axis in range(3):
        # one axis: states (p (m), v (m), x_c (m nc)); wind w (m) on that axis
        a_p = jac_x[np.ix_([axis, 3 + axis], [axis, 3 + axis])]
        b_a, b_w = jac_u[[axis, 3 + axis], axis], jac_u[[axis, 3 + axis], 4 + axis]
        eye_m = np.eye(m)
        A = np.zeros((2 * m + m * nc,) * 2)
        A[:2 * m, :2 * m] = np.kron(a_p, eye_m)
        Cx = np.kron(eye_m, N.C)          # u = sigma (C x_c + D xi), xi = L_f p
        A[:2 * m, :m] += sigma * np.kron(b_a[:, None], N.D[0, 0] * L_f)
        A[:2 * m, 2 * m:] = sigma * np.kron(b_a[:, None], Cx)
        A[2 * m:, :m] = np.kron(L_f, N.B)  # x_c' = A_c x_c + B_c xi
        A[2 * m:, 2 * m:] = np.kron(eye_m, N.A)
        B = np.zeros((A.shape[0], m))
        B[:2 * m] = np.kron(b_w[:, None], eye_m)
        offsets[:, axis] = -(np.linalg.solve(A, B) @ np.full(m, MEAN[axis]))[:m]
    return offsets


def test_constant_wind_offset_equals_the_closed_loop_dc_gain() -> None:
    data = _hover(wind={"mean": list(MEAN)})
    result = run_scenario(loads_scenario(data))
    assert result.completed, result.status
    expected = _dc_offset(data)
    # the formula it must agree with: u = -D w at rest, so e = -(sigma N(0) L_f)^-1 D w
    sc = loads_scenario(data).scenario
    L_f = laplacians(scenario_topology(sc)).L_f.toarray()
    n0 = -1.0 / 10.0  # N(0) of exp1's N(s) = -(s + 1) / (s + 10)
    d_w = np.array([DRAG["drag_xy"], DRAG["drag_xy"], DRAG["drag_z"]]) * MEAN
    np.testing.assert_allclose(expected, -np.linalg.solve(sc.controller.sigma * n0 * L_f,
                                                          np.tile(d_w, (4, 1))), rtol=1e-12)
    assert np.abs(expected).max() > 0.1  # a real offset (m), not a vanishing one
    # after 60 s the sampled loop sits at the continuous DC gain (the hold keeps the DC
    # gain; the slowest closed-loop mode has decayed): measured 2e-14 m, 1e-9 m allowed
    np.testing.assert_allclose(result.recording.e[-1], expected, rtol=0, atol=1e-9)
    still = run_scenario(loads_scenario(_hover()))
    assert np.abs(still.recording.e[-1]).max() < 1e-6  # without wind it settles at zero


def test_still_air_is_bit_identical_to_no_wind_section() -> None:
    a = run_scenario(loads_scenario(_hover()))
    b = run_scenario(loads_scenario(_hover(wind={"mean": [0.0, 0.0, 0.0]})))
    assert np.array_equal(a.recording.y, b.recording.y) and np.array_equal(a.recording.u, b.recording.u)


def test_dryden_filters_have_the_dryden_autocorrelation_at_every_lag() -> None:
    T, h, sigma = 1.5, 0.01, 0.7
    for first_order, R in ((True, lambda tau: sigma**2 * np.exp(-tau / T)),
                           (False, lambda tau: sigma**2 * (1 - tau / (2 * T)) * np.exp(-tau / T))):
        f = dryden_filter(sigma=sigma, time_constant=T, step=h, first_order=first_order)
        for lag in (0, 1, 10, 100, 300):
            assert f.autocovariance(lag) == pytest.approx(R(lag * h), rel=1e-9, abs=1e-12)


def test_dryden_samples_match_their_variance_and_correlation() -> None:
    sigma, L, mean, h, m, n = (0.5, 0.4, 0.3), (2.0, 2.0, 1.0), (2.0, 0.0, 0.0), 0.01, 200, 3000
    gusts = DrydenTurbulence(sigma=sigma, length_scale=L, mean=mean, step=h, m=m,
                             rng=np.random.default_rng(3))
    w = np.stack([gusts.sample() for _ in range(n)])  # (n, m, 3); mean along +x: u = x
    var = (w**2).mean(axis=(0, 1))
    for j in range(3):
        f = gusts.filters[j]
        # standard error of the sample variance of a Gaussian process: 2/(n m) sum R(k)^2
        # (lags beyond 1000 steps = 10 time constants add < 1e-8 of the sum)
        r2 = sum((2 - (k == 0)) * f.autocovariance(k) ** 2 * (1 - k / n) for k in range(1000))
        se = np.sqrt(2.0 * r2 / (n * m))
        assert abs(var[j] - sigma[j] ** 2) < 4 * se, (j, var[j], se)
    lag1 = (w[1:, :, 0] * w[:-1, :, 0]).mean()
    assert lag1 / var[0] == pytest.approx(np.exp(-h * 2.0 / 2.0), abs=0.005)
    # seeded: the same stream gives the same gusts
    again = DrydenTurbulence(sigma=sigma, length_scale=L, mean=mean, step=h, m=m,
                             rng=np.random.default_rng(3))
    assert np.array_equal(again.sample(), w[0])


def test_turbulent_run_is_bit_identical_per_seed_and_depends_on_it() -> None:
    wind = {"mean": [2.0, 1.0, 0.0], "turbulence": "dryden", "sigma": [0.5, 0.5, 0.25]}
    data = _hover(wind=wind)
    data["simulation"]["duration"] = 5.0
    a, b = (run_scenario(loads_scenario(data)) for _ in range(2))
    assert np.array_equal(a.recording.y, b.recording.y)
    data["seed"] = 1
    c = run_scenario(loads_scenario(data))
    assert not np.array_equal(a.recording.y, c.recording.y)


def test_wind_fields_are_validated() -> None:
    no_drag = _hover(wind={"mean": [1.0, 0.0, 0.0]})
    no_drag["plant"] = {"model": "double-integrator"}
    assert any("acts through the plants' drag" in p.message for p in validate_scenario(no_drag))
    calm = _hover(wind={"turbulence": "dryden", "sigma": [0.1, 0.1, 0.1]})
    assert any(p.path == "wind.mean" for p in validate_scenario(calm))
    unused = _hover(wind={"mean": [1.0, 0.0, 0.0], "sigma": [0.1, 0.0, 0.0]})
    assert any("used only by turbulence = 'dryden'" in p.message for p in validate_scenario(unused))
