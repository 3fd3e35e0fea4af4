"""Quadcopter + inner-loop model (CasADi): physics, inner-loop response, limits.

Every trajectory is integrated here with our own fixed-step RK4 (h = 1 ms, the FMU's
default sub-step) built from the model's ``ode`` and ``project`` functions.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from niswarm.models import (
    ATTITUDE_POLE,
    BANDWIDTH_XY,
    BANDWIDTH_Z,
    RISE_TIME_90,
    RISE_TIME_90_YAW,
    RISE_TIME_90_Z,
    YAW_POLE,
    QuadcopterParams,
    QuadcopterParamsError,
    design_inner_loop_gains,
    inner_loop_figures,
    quadcopter_model,
)

H = 1e-3  # s, RK4 step
RK4_REAL_AXIS_LIMIT = 2.785  # |λ h| bound of RK4's stability region on the real axis


@pytest.fixture(scope="module")
def params() -> QuadcopterParams:
    return QuadcopterParams()


@pytest.fixture(scope="module")
def model(params):
    return quadcopter_model(params)


@pytest.fixture(scope="module")
def rk4_step(model):
    x = ca.SX.sym("x", len(model.states))
    u = ca.SX.sym("u", len(model.inputs))
    p = ca.SX.sym("p", len(model.parameters))

    def f(xx):
        return model.ode(xx, u, p)

    k1 = f(x)
    k2 = f(x + H / 2 * k1)
    k3 = f(x + H / 2 * k2)
    k4 = f(x + H * k3)
    return ca.Function("rk4", [x, u, p], [model.project(x + H / 6 * (k1 + 2 * k2 + 2 * k3 + k4))])


def simulate(rk4_step, x0, u, p, duration):
    """States (17, n+1) at t_k = k H; u (4,) constant or (4, n) held over each step
    (a_cmd, yaw_cmd; the wind inputs are padded with zeros: still air)."""
    n = int(round(duration / H))
    u = np.asarray(u, float)
    still_air = np.zeros((rk4_step.size1_in(1) - u.shape[0], *u.shape[1:]))
    u = np.concatenate([u, still_air])
    us = np.tile(u[:, None], (1, n)) if u.ndim == 1 else u
    xs = rk4_step.mapaccum(n)(x0, us, np.tile(np.asarray(p, float)[:, None], (1, n)))
    return np.hstack([np.asarray(x0, float)[:, None], np.asarray(xs)])


def initial_state(model, p):
    return np.asarray(model.init(p), float).ravel()


def body_z(xs):
    w, x, y, z = xs[6:10]
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def acceleration(xs, params):
    """p'' from the states: R e_z * sum(T) / m - g e_z (3, n)."""
    return body_z(xs) * xs[13:17].sum(axis=0) / params.mass - np.array([[0], [0], [params.gravity]])


def tilt(xs):
    return np.arccos(np.clip(body_z(xs)[2], -1.0, 1.0))


def yaw(xs):
    w, x, y, z = xs[6:10]
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def crossing_time(t, y, level):
    """First time y crosses ``level`` upwards, linearly interpolated."""
    k = int(np.argmax(y >= level))
    assert k > 0 and y[k] >= level, "the signal never reaches the level"
    return t[k - 1] + (level - y[k - 1]) * (t[k] - t[k - 1]) / (y[k] - y[k - 1])


# --- contract and ports -------------------------------------------------------------


def test_model_matches_the_spec_and_only_the_accelerometer_has_feedthrough(model):
    assert model.check() == []
    assert [v.name for v in model.inputs] == ["a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd",
                                             "wind.x", "wind.y", "wind.z", "motors_off"]
    assert [v.name for v in model.outputs] == [
        "pos.x", "pos.y", "pos.z", "vel.x", "vel.y", "vel.z", "q.w", "q.x", "q.y", "q.z",
        "omega.x", "omega.y", "omega.z", "thrust.1", "thrust.2", "thrust.3", "thrust.4",
        "imu.acc.x", "imu.acc.y", "imu.acc.z", "imu.gyro.x", "imu.gyro.y", "imu.gyro.z"]
    names = [v.name for v in model.parameters]
    for required in ("init_pos.x", "init_vel.z", "init_yaw", "mass", "inertia.xx", "arm",
                     "inertia_products.yz", "torque_coeff", "motor_tau", "motor_thrust_max",
                     "tilt_max", "att_p", "att_rate_p", "att_rate_d", "drag_xy"):
        assert required in names
    x, u, p = (ca.SX.sym(n, model.output.size1_in(k)) for k, n in enumerate("xup"))
    jac_u = ca.jacobian(model.output(x, u, p), u)
    assert jac_u[:17, :].nnz() == 0  # the state outputs depend on the state only
    # the accelerometer feels the drag, hence the wind (inputs 4..6), nothing else
    rows, cols = jac_u.sparsity().get_triplet()
    assert {r for r in rows} == {17, 18, 19} and {c for c in cols} == {4, 5, 6}
    assert ca.jacobian(model.ode(x, u, p), u).nnz() > 0  # a_cmd enters the ODE


# --- physics against independent hand computations ----------------------------------


def test_hover_thrust_is_a_quarter_of_the_weight_and_hover_is_an_equilibrium(model, params):
    p = params.values()
    x0 = initial_state(model, p)
    # m g / 4 computed here, not by the model; 1e-12 N is ~1e-11 relative: round-off.
    assert np.allclose(x0[13:17], params.mass * params.gravity / 4, rtol=0, atol=1e-12)
    xdot = np.asarray(model.ode(x0, [0] * len(model.inputs), p), float).ravel()
    assert np.max(np.abs(xdot)) < 1e-12  # exact trim: the inner loop commands m g / 4 too


def test_mixer_torques_match_cross_products(model, params):
    thrusts = np.array([0.05, 0.07, 0.06, 0.08])  # N, motors 1..4
    x = np.zeros(len(model.states))
    x[6] = 1.0  # level, heading +x
    x[13:17] = thrusts
    xdot = np.asarray(model.ode(x, [0] * len(model.inputs), params.values()), float).ravel()
    d = params.arm / math.sqrt(2)
    # Crazyflie layout: M1 front-right, M2 rear-right, M3 rear-left, M4 front-left;
    # M1, M3 spin counter-clockwise (reaction torque -z), M2, M4 clockwise (+z).
    positions = d * np.array([[1, -1, 0], [-1, -1, 0], [-1, 1, 0], [1, 1, 0]])
    spin = np.array([-1, 1, -1, 1])
    torque = sum(np.cross(r, [0, 0, t]) for r, t in zip(positions, thrusts))
    torque = torque + np.array([0, 0, params.torque_coeff * spin @ thrusts])
    # omega = 0, so I omega' = tau with the full inertia tensor (products of inertia
    # included); 1e-12 relative is round-off.
    (xx, yy, zz), (xy, xz, yz) = params.inertia, params.inertia_products
    inertia = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
    assert np.allclose(inertia @ xdot[10:13], torque, rtol=1e-12, atol=1e-20)
    assert np.allclose(xdot[3:6], [0, 0, thrusts.sum() / params.mass - params.gravity],
                       rtol=1e-12, atol=1e-12)


def test_quaternion_is_wxyz_body_to_world(model, params):
    # +90 deg about world x: body z points to world -y, so thrust accelerates along -y.
    c = math.sqrt(0.5)
    x = np.zeros(len(model.states))
    x[6:10] = [c, c, 0, 0]
    x[13:17] = 0.1
    xdot = np.asarray(model.ode(x, [0] * len(model.inputs), params.values()), float).ravel()
    f = 0.4 / params.mass
    assert np.allclose(xdot[3:6], [0, -f, -params.gravity], rtol=0, atol=1e-12)
    # Output order is (w, x, y, z) and init_yaw gives a rotation about +Z.
    p = params.with_overrides(init_yaw=0.7).values()
    y0 = np.asarray(model.output(model.init(p), [0] * len(model.inputs), p), float).ravel()
    assert np.allclose(y0[6:10], [math.cos(0.35), 0, 0, math.sin(0.35)], rtol=0, atol=1e-15)


# --- inner-loop response ------------------------------------------------------------


def test_hover_10_s_drifts_less_than_1_mm(model, rk4_step, params):
    p = params.with_overrides(init_pos=(1.0, -2.0, 0.5), init_yaw=0.3).values()
    xs = simulate(rk4_step, initial_state(model, p), [0, 0, 0, 0.3], p, 10.0)
    drift = np.max(np.linalg.norm(xs[0:3] - xs[0:3, :1], axis=0))
    assert drift < 1e-3  # the acceptance bound; measured: 0 (exact trim)


@pytest.mark.parametrize("axis, rise", [(0, RISE_TIME_90), (1, RISE_TIME_90),
                                        (2, RISE_TIME_90_Z)])
def test_unit_step_reaches_90_percent_within_the_rise_time(model, rk4_step, params, axis,
                                                           rise):
    p = params.values()
    u = np.zeros(4)
    u[axis] = 1.0
    xs = simulate(rk4_step, initial_state(model, p), u, p, 3.0)
    t = H * np.arange(xs.shape[1])
    # The inner loop's output: the thrust acceleration (p'' less the rotor drag -D v,
    # which the inner loop does not compensate and the figure does not include).
    measured = acceleration(xs, params)[axis]
    t90 = crossing_time(t, measured, 0.9)
    # Within the stated rise time, and the constant is sharp (not a loose bound): the
    # nonlinear 1 m/s2 step is within 2 % of the linear design figure.
    assert 0.98 * rise <= t90 <= rise
    final = acceleration(xs[:, -1:], params).ravel()
    # Exact model inversion, no integrator needed: the steady state is exact (1e-9 is
    # round-off), far inside the 1 % acceptance.
    assert np.allclose(final, u[:3], rtol=0, atol=1e-9)


def test_yaw_step_reaches_90_percent_within_the_rise_time(model, rk4_step, params):
    p = params.values()
    step = 0.2  # rad: small-signal (sin(0.2)/0.2 = 0.993)
    xs = simulate(rk4_step, initial_state(model, p), [0, 0, 0, step], p, 4.0)
    t90 = crossing_time(H * np.arange(xs.shape[1]), yaw(xs), 0.9 * step)
    assert 0.98 * RISE_TIME_90_YAW <= t90 <= RISE_TIME_90_YAW
    assert abs(yaw(xs[:, -1:])[0] - step) < 1e-9
    # A heading change does not tilt the body: exactly (0) with a diagonal inertia; the
    # products of inertia couple the yaw rate into roll/pitch (measured 5.4e-6 rad).
    assert np.max(tilt(xs)) < 1e-5
    q = params.with_overrides(inertia_products=(0.0, 0.0, 0.0))
    assert np.max(tilt(simulate(rk4_step, initial_state(model, q.values()),
                                [0, 0, 0, step], q.values(), 1.0))) < 1e-12


def test_design_figures_match_the_stated_constants(params):
    fig = inner_loop_figures(params)
    p_att = ATTITUDE_POLE
    # Independent closed forms: Erlang-3 step (90 % at x = 5.32232 solving
    # 1 - e^-x (1 + x + x^2/2) = 0.9) and |p^3/(jw+p)^3|^2 = 1/2.
    x90 = 5.322320
    assert abs(1 - math.exp(-x90) * (1 + x90 + x90 * x90 / 2) - 0.9) < 1e-6
    assert fig.horizontal.rise_time_90 == pytest.approx(x90 / p_att, rel=1e-5)
    assert fig.horizontal.bandwidth == pytest.approx(p_att * math.sqrt(2 ** (1 / 3) - 1),
                                                     rel=1e-9)
    assert fig.vertical.rise_time_90 == pytest.approx(math.log(10) * params.motor_tau, rel=1e-5)
    assert fig.vertical.bandwidth == pytest.approx(1 / params.motor_tau, rel=1e-9)
    # Constants are the figures rounded up by less than 1 %.
    for figure, constant in ((fig.horizontal.rise_time_90, RISE_TIME_90),
                             (fig.vertical.rise_time_90, RISE_TIME_90_Z),
                             (fig.yaw.rise_time_90, RISE_TIME_90_YAW)):
        assert figure <= constant <= 1.01 * figure
    assert BANDWIDTH_XY == pytest.approx(fig.horizontal.bandwidth, rel=1e-3)
    assert BANDWIDTH_Z == pytest.approx(fig.vertical.bandwidth, rel=1e-3)
    assert np.allclose(sorted(abs(s) for s in fig.horizontal.poles), p_att, rtol=1e-4)
    assert np.allclose(sorted(abs(s) for s in fig.yaw.poles), YAW_POLE, rtol=1e-4)
    # The design rule: p = 35 rad/s makes the bandwidth the identified 17.8 rad/s of a
    # stock-firmware Crazyflie (drone-models so_rpy_rotor cf2x_L250:
    # 257.2 / (s^2 + 20.2 s + 257.2), whose -3 dB point is computed here).
    w = np.linspace(10.0, 30.0, 2_000_001)
    identified = w[np.argmin(np.abs(np.abs(257.2 / ((1j * w) ** 2 + 20.2j * w + 257.2)) ** 2 - 0.5))]
    assert fig.horizontal.bandwidth == pytest.approx(identified, rel=0.005)


@pytest.mark.parametrize("axis, bandwidth", [(0, BANDWIDTH_XY), (2, BANDWIDTH_Z)])
def test_measured_gain_at_the_stated_bandwidth_is_minus_3_db(model, rk4_step, params, axis,
                                                              bandwidth):
    """A small sine in a_cmd at the stated bandwidth comes out at 1/sqrt(2) amplitude."""
    p = params.values()
    n = int(round(3.0 / H))
    t = H * np.arange(n)
    u = np.zeros((4, n))
    u[axis] = 0.1 * np.sin(bandwidth * (t + H / 2))  # sampled mid-step: no ZOH phase bias
    xs = simulate(rk4_step, initial_state(model, p), u, p, 3.0)
    a = acceleration(xs, params)[axis, 1:]  # a at t_k + H, after step k
    tail = t > 1.0  # transients (slowest pole 66.7 rad/s) decayed by e^-66
    basis = np.column_stack([np.sin(bandwidth * (t + H)), np.cos(bandwidth * (t + H))])[tail]
    coeffs, *_ = np.linalg.lstsq(basis, a[tail], rcond=None)
    gain = np.hypot(*coeffs) / 0.1
    # 1 % covers the 1 ms input hold (sinc(w h / 2) is 1 - 5e-5 here, 1 - 2e-3 for z)
    # and the small-amplitude nonlinearity.
    assert gain == pytest.approx(1 / math.sqrt(2), rel=0.01)


def test_rk4_with_1_ms_is_well_inside_its_stability_region(model, params):
    p = params.values()
    x0 = initial_state(model, p)
    x = ca.SX.sym("x", len(model.states))
    jac = ca.Function("j", [x], [ca.jacobian(model.ode(x, [0] * len(model.inputs), p), x)])
    lam = np.linalg.eigvals(np.asarray(jac(x0), float))
    assert np.max(lam.real) < 1e-9  # hover is stable (zeros: position, heading, |q|)
    # The fastest modes are the attitude triple pole (35 rad/s; the motor lag 1/tau =
    # 13.9 rad/s is slower): |lambda| h = 0.035 vs RK4's 2.785.
    fastest = max(ATTITUDE_POLE, 1 / params.motor_tau)
    assert np.max(np.abs(lam)) == pytest.approx(fastest, rel=1e-4)
    assert np.max(np.abs(lam)) * H < 0.1 * RK4_REAL_AXIS_LIMIT


# --- limits -------------------------------------------------------------------------


def test_large_command_respects_tilt_and_thrust_limits(model, rk4_step, params):
    p = params.values()
    xs = simulate(rk4_step, initial_state(model, p), [30, 0, 0, 0], p, 3.0)
    # Linear design: critically damped triple pole, no overshoot (1e-15 rad with a
    # diagonal inertia); the products of inertia couple the axes: measured 2.4e-9 rad.
    assert np.max(tilt(xs)) <= params.tilt_max + 1e-8
    assert np.min(xs[13:17]) >= params.motor_thrust_min - 1e-12
    assert np.max(xs[13:17]) <= params.motor_thrust_max + 1e-12
    # Vertical priority: altitude held, horizontal acceleration g tan(tilt_max).
    final = acceleration(xs[:, -1:], params).ravel()
    assert np.allclose(final, [params.gravity * math.tan(params.tilt_max), 0, 0],
                       rtol=0, atol=1e-9)


@pytest.mark.parametrize("a_z, limit", [(30.0, "collective_thrust_max"),
                                        (-30.0, "collective_thrust_min")])
def test_vertical_command_saturates_at_the_collective_limit(model, rk4_step, params, a_z,
                                                            limit):
    p = params.values()
    xs = simulate(rk4_step, initial_state(model, p), [0, 0, a_z, 0], p, 3.0)  # 42 motor lags
    expected = getattr(params, limit) / params.mass - params.gravity
    assert acceleration(xs[:, -1:], params)[2, 0] == pytest.approx(expected, abs=1e-9)


def test_yaw_yields_to_the_collective_thrust_when_motors_saturate(model, rk4_step, params):
    p = params.values()
    # Full climb (collective 90 % of max) plus a 1 rad heading step: the motors have
    # only 10 % headroom, so the yaw torque is cut, not the collective thrust.
    xs = simulate(rk4_step, initial_state(model, p), [0, 0, 30, 1.0], p, 5.0)
    settled = xs[13:17, 3000:].sum(axis=0)  # after 3 s = 42 motor time constants
    # The commanded sum is exactly collective_thrust_max; the lag has decayed to e^-42.
    assert np.max(np.abs(settled - params.collective_thrust_max)) < 1e-12
    assert np.max(xs[13:17]) <= params.motor_thrust_max + 1e-12
    assert abs(yaw(xs[:, -1:])[0] - 1.0) < 1e-3  # the heading still gets there


def test_random_large_commands_keep_limits_and_a_unit_quaternion(model, rk4_step, params):
    rng = np.random.default_rng(12345)
    p = params.values()
    x = initial_state(model, p)
    worst_tilt, worst_norm = 0.0, 0.0
    for _ in range(40):  # 40 segments of 0.25 s, each a random large command
        u = np.concatenate([rng.uniform(-40, 40, 3), rng.uniform(-3, 3, 1)])
        xs = simulate(rk4_step, x, u, p, 0.25)
        worst_tilt = max(worst_tilt, float(np.max(tilt(xs))))
        worst_norm = max(worst_norm, float(np.max(np.abs(np.linalg.norm(xs[6:10], axis=0) - 1))))
        assert np.min(xs[13:17]) >= params.motor_thrust_min - 1e-12
        assert np.max(xs[13:17]) <= params.motor_thrust_max + 1e-12
        x = xs[:, -1]
    # Transient tilt overshoot only when the roll/pitch torque saturates (collective at
    # its minimum, near-zero motors) while yawing at ~4 rad/s: measured <= 0.23 deg
    # over such sweeps; 0.5 deg bounds it.
    assert worst_tilt <= params.tilt_max + math.radians(0.5)
    assert worst_norm < 1e-9


# --- parameters ---------------------------------------------------------------------


def test_overrides_by_field_and_fmi_name_reach_the_model(params):
    q = params.with_overrides(mass=0.034, **{"init_pos.z": 1.5, "inertia.zz": 3e-5})
    assert (q.mass, q.init_pos, q.inertia[2]) == (0.034, (0.0, 0.0, 1.5), 3e-5)
    model = quadcopter_model(q)
    starts = {v.name: v.start for v in model.parameters}
    assert starts["mass"] == 0.034 and starts["init_pos.z"] == 1.5
    x0 = initial_state(model, q.values())
    assert x0[2] == 1.5 and np.allclose(x0[13:17], 0.034 * q.gravity / 4, atol=1e-15)


@pytest.mark.parametrize("overrides, message", [
    ({"mas": 0.03}, "unknown quadcopter parameter 'mas'"),
    ({"mass": -1.0}, "'mass' must be > 0 (got -1.0)"),
    ({"tilt_max": 2.0}, "'tilt_max' must be in (0, pi/2) rad (got 2.0)"),
    ({"mass": float("nan")}, "'mass' must be finite"),
    ({"inertia": (1e-5, 1e-5)}, "'inertia' must have 3 components (got 2)"),
    ({"att_rate_d": -0.9}, "'att_rate_d' must be > motor_tau * att_p - 1"),
    ({"att_kd": 1.0}, "unknown quadcopter parameter 'att_kd'"),
    ({"inertia_products": (2e-5, 0, 0)}, "must be positive definite"),
    ({"mass": 0.1}, "the weight mass * gravity"),
    ({"motor_thrust_max": "big"}, "'motor_thrust_max' must be a real number"),
])
def test_invalid_overrides_name_what_is_wrong(params, overrides, message):
    with pytest.raises(QuadcopterParamsError) as err:
        params.with_overrides(**overrides)
    assert message in str(err.value)
    assert isinstance(err.value, ValueError)


def test_designed_gains_are_the_defaults_and_place_the_poles():
    defaults = QuadcopterParams()
    gains = design_inner_loop_gains(defaults.motor_tau)
    for name, value in gains.as_overrides().items():
        assert value == pytest.approx(getattr(defaults, name), rel=1e-12)
    for tau, pole in ((0.02, 50.0), (0.072, 35.0), (0.1, 20.0)):
        g = design_inner_loop_gains(tau, attitude_pole=pole, yaw_pole=8.0)
        # Closed form: the characteristic polynomial tau s^3 + (1 + k_d) s^2 + k_w s + k_w k_a
        # equals tau (s + p)^3 coefficient by coefficient.
        assert np.allclose([tau, 1 + g.att_rate_d, g.att_rate_p, g.att_rate_p * g.att_p],
                           tau * np.poly([-pole] * 3), rtol=1e-12)
        q = defaults.with_overrides(motor_tau=tau, **g.as_overrides())
        fig = inner_loop_figures(q)
        assert np.allclose([abs(s) for s in fig.horizontal.poles], pole, rtol=1e-4)
        assert np.allclose([abs(s) for s in fig.yaw.poles], 8.0, rtol=1e-4)
    # Routh-Hurwitz on the closed form: stable iff 1 + k_d > tau k_a (k_w, k_a > 0); just
    # inside the bound the roots are in Re s < 0, just outside one pair crosses.
    tau, k_a, k_w = 0.072, 10.0, 200.0
    for k_d, stable in ((tau * k_a - 1 + 1e-3, True), (tau * k_a - 1 - 1e-3, False)):
        roots = np.roots([tau, 1 + k_d, k_w, k_w * k_a])
        assert (np.max(roots.real) < 0) == stable
    with pytest.raises(ValueError, match="'attitude_pole' must be > 0"):
        design_inner_loop_gains(0.072, attitude_pole=0.0)
