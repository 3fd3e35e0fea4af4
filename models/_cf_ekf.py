"""The Crazyflie's own estimator, the error-state EKF, as an FMU model (one per agent).

The steps are :mod:`._cf_ekf_core` (the firmware's ``kalman_core``, bitcraze/
crazyflie-firmware 2a18fc29, read not copied; Mueller, Hamer & D'Andrea, ICRA 2015).  This
module wires them to ports, for ``slots`` measurement slots and ``anchors`` anchors (build-
time sizes: one FMU variant per pair):

* **Output (prediction and correction, direct feedthrough)** at t_k: the prior — the
  posterior of t_{k-1} held in the state, predicted over the last step h with this point's
  ``imu.*``, which must be the IMU readings averaged over [t_{k-1}, t_k] (the crazyflie
  plant's ``imu_mean.*``: ``estimator_kalman.c`` accumulates every 1 kHz sample and predicts
  every 10 ms with their mean, at the end of the interval), after h / loop_period − 1 loop
  ticks of process noise, then one more tick (the task adds the noise every 1 ms loop; none
  at the first point) — then for j = 1..M with ``uwb.ok.<j>`` = 1, in that order, one
  scalar update with ``uwb.z.<j>``:
  TWR (``uwb.mode`` = 0) the range to anchor ``uwb.a.<j>`` (``mm_distance.c``: no outlier
  rejection in the firmware's default), TDoA (1) d(b_j) − d(a_j) (``mm_tdoa.c``) through
  the firmware's integrator outlier filter (``outlierFilterTdoa.c``), each with std
  ``uwb.std``; then the finalisation (attitude error into q).  Outputs: ``pos.*``,
  ``vel.*`` (world: R(q) v_body), ``q.*``, ``vel_body.*``, ``pos_std.*``, ``att_std.*``
  (√P of the attitude error), ``nis`` (Σ ν²/S over the updates used at this point, χ² with
  ``nis.dof`` degrees of freedom for a consistent filter), ``nis.dof`` and ``rejected``
  (slots with a measurement that the outlier filter refused).
* **Update (fmi2DoStep(t_k, h))**: the state becomes the output's posterior at t_k and h
  (the firmware predicts every 10 ms: the communication step should be the firmware's 10 ms).

Initial state (``kalmanCoreInit``): ``init_pos.*``, zero velocity, q the yaw ``init_yaw``,
P diagonal from the ``std_init_*`` parameters (the firmware's defaults:
``kalman_core_params_defaults.h``).  Difference from the firmware: its first prediction
uses R = I even with a non-zero initial yaw; here R(q).
"""

from __future__ import annotations

import casadi as ca

from . import _cf_ekf_core as core
from ._lps import uwb_input_names
from ._spec import DiscreteModel, Variable

__all__ = ["CF_EKF_PARAMETERS", "cf_ekf_model", "cf_ekf_inputs", "cf_ekf_outputs", "CF_EKF_STATES"]

_AXES = ("x", "y", "z")
_SRC = "kalman_core_params_defaults.h @2a18fc29"
# name, unit, start, description: the firmware's defaults (CF2, not GENERAL_PURPOSE)
CF_EKF_PARAMETERS = (
    ("uwb.mode", "1", 1.0, "0: TWR ranges to anchor a_j; 1: TDoA d(b_j) - d(a_j)"),
    ("uwb.std", "m", 0.15, "std of one UWB measurement (firmware: TDoA 0.15, TWR 0.25)"),
    ("flying", "1", 1.0, "1: supervisorIsFlying (thrust only from acc.z); 0: on the ground"),
    ("attitude_reversion", "1", 0.001, f"attitudeReversion when not flying ({_SRC})"),
    ("loop_period", "s", 0.001, "estimator task loop period (process noise per tick)"),
    ("cmsis_trig", "1", 1.0, "1: sin/cos of the quaternion steps as CMSIS arm_sin_f32/arm_cos_f32 "
                             "(table interpolation, as the firmware); 0: exact"),
    ("proc_noise_acc_xy", "m/s2", 0.5, f"procNoiseAcc_xy ({_SRC})"),
    ("proc_noise_acc_z", "m/s2", 1.0, f"procNoiseAcc_z ({_SRC})"),
    ("proc_noise_vel", "m/s", 0.0, f"procNoiseVel ({_SRC})"),
    ("proc_noise_pos", "m", 0.0, f"procNoisePos ({_SRC})"),
    ("proc_noise_att", "rad", 0.0, f"procNoiseAtt ({_SRC})"),
    ("meas_noise_gyro_rp", "rad/s", 0.1, f"measNoiseGyro_rollpitch ({_SRC})"),
    ("meas_noise_gyro_yaw", "rad/s", 0.1, f"measNoiseGyro_yaw ({_SRC})"),
    ("std_init_pos_xy", "m", 100.0, f"stdDevInitialPosition_xy ({_SRC})"),
    ("std_init_pos_z", "m", 1.0, f"stdDevInitialPosition_z ({_SRC})"),
    ("std_init_vel", "m/s", 0.01, f"stdDevInitialVelocity ({_SRC})"),
    ("std_init_att_rp", "rad", 0.01, f"stdDevInitialAttitude_rollpitch ({_SRC})"),
    ("std_init_att_yaw", "rad", 0.01, f"stdDevInitialAttitude_yaw ({_SRC})"),
    *((f"init_pos.{a}", "m", 0.0, f"initial position estimate ({a})") for a in _AXES),
    ("init_yaw", "rad", 0.0, "initial yaw estimate (initialYaw)"),
)
_FIXED = len(CF_EKF_PARAMETERS)
CF_EKF_STATES = (*(f"p.{a}" for a in _AXES), *(f"v.{a}" for a in _AXES), "q.w", "q.x", "q.y",
                 "q.z", *(f"P.{i}.{j}" for i in range(9) for j in range(i, 9)),
                 "outlier.integrator", "outlier.open", "outlier.last_ms", "now_ms", "h")


def cf_ekf_inputs(slots: int) -> tuple[str, ...]:
    """The input names for ``slots`` measurement slots."""
    return (*(f"imu.acc.{a}" for a in _AXES), *(f"imu.gyro.{a}" for a in _AXES),
            *uwb_input_names(slots))  # the LPS stage's contract (niswarm.models._lps)


def cf_ekf_outputs() -> tuple[str, ...]:
    """The output names (the same for every size)."""
    return (*(f"pos.{a}" for a in _AXES), *(f"vel.{a}" for a in _AXES), "q.w", "q.x", "q.y", "q.z",
            *(f"vel_body.{a}" for a in _AXES), *(f"pos_std.{a}" for a in _AXES),
            *(f"att_std.{a}" for a in _AXES), "nis", "nis.dof", "rejected")


def _variables(slots: int, anchors: int) -> tuple[tuple[Variable, ...], ...]:
    states = tuple(Variable(n, "1", 0.0, "filter state") for n in CF_EKF_STATES)
    units = {"imu.acc": ("m/s2", "IMU specific force, body frame"),
             "imu.gyro": ("rad/s", "IMU angular rate, body frame"),
             "uwb.z": ("m", "TWR range or TDoA difference d(b) - d(a) of slot"),
             "uwb.ok": ("1", "1: slot has a new measurement at this point")}
    inputs = tuple(Variable(n, units[n.rsplit(".", 1)[0]][0], 0.0,
                            f"{units[n.rsplit('.', 1)[0]][1]} ({n.rsplit('.', 1)[1]})")
                   for n in cf_ekf_inputs(slots))
    desc = {"pos": ("m", "estimated position, world"), "vel": ("m/s", "estimated velocity, world"),
            "q": ("1", "estimated attitude quaternion body to world"),
            "vel_body": ("m/s", "estimated velocity, body frame (the filter state)"),
            "pos_std": ("m", "posterior position std"),
            "att_std": ("rad", "posterior attitude-error std (body axis)"),
            "nis": ("1", "sum of nu^2/S over the updates used at this point"),
            "nis.dof": ("1", "number of updates used at this point"),
            "rejected": ("1", "measurements refused by the outlier filter at this point")}
    outputs = tuple(Variable(n, desc[n if n in desc else n.rsplit(".", 1)[0]][0],
                             1.0 if n == "q.w" else 0.0,
                             desc[n if n in desc else n.rsplit(".", 1)[0]][1])
                    for n in cf_ekf_outputs())
    params = tuple(Variable(n, unit, start, desc) for n, unit, start, desc in CF_EKF_PARAMETERS)
    params += tuple(Variable(f"uwb.{c}.{j}", "1", float(j if c == "a" else (j % anchors) + 1),
                             f"1-based anchor index {c} of slot {j}")
                    for j in range(1, slots + 1) for c in "ab")
    params += tuple(Variable(f"anchor.{i}.{a}", "m", 0.0, f"anchor {i} position ({a})")
                    for i in range(1, anchors + 1) for a in _AXES)
    return states, inputs, outputs, params


class _Params:
    """Symbolic parameters by name."""

    def __init__(self, p: ca.SX, params: tuple[Variable, ...]) -> None:
        self._index = {v.name: k for k, v in enumerate(params)}
        self._p = p

    def __getitem__(self, name: str) -> ca.SX:
        return self._p[self._index[name]]

    def noise(self) -> core.NoiseParams:
        return core.NoiseParams(self["proc_noise_acc_xy"], self["proc_noise_acc_z"],
                                self["proc_noise_vel"], self["proc_noise_pos"],
                                self["proc_noise_att"], self["meas_noise_gyro_rp"],
                                self["meas_noise_gyro_yaw"])

    def anchor(self, index: ca.SX, anchors: int) -> ca.SX:
        """Anchor ``index`` (1-based, a real parameter) as a 3-vector (0 when none)."""
        out = ca.SX.zeros(3)
        for i in range(1, anchors + 1):
            here = ca.vertcat(*(self[f"anchor.{i}.{a}"] for a in _AXES))
            out = ca.if_else(ca.fabs(index - i) < 0.5, here, out)
        return out


def _initial_quaternion(par: _Params) -> ca.SX:
    c, s = core.half_angle(par["init_yaw"], par["cmsis_trig"])
    return ca.vertcat(c, 0.0, 0.0, s)


def _prior(x: ca.SX, u: ca.SX, par: _Params) -> ca.SX:
    """The prior at this point (the state's first 59 entries): the posterior of the last
    point predicted over the last step h (the state ``h``; none at the first point, h = 0)
    with this point's IMU — the readings averaged over that step, as the firmware's
    prediction takes them — after ticks − 1 loop ticks of process noise, then one more tick
    (the 1 kHz task loop's order); ticks = round(h / loop_period)."""
    h, tick = x[59], par["loop_period"]
    ticks = ca.fmax(ca.floor(h / tick + 0.5), 1.0)
    P = core.process_noise(core.unpack_upper(x[10:55]), ticks - 1, tick, par.noise())
    pos, vel, q, P = core.predict(x[0:3], x[3:6], x[6:10], P, u[0:3], u[3:6], h, par["flying"],
                                  par["attitude_reversion"], _initial_quaternion(par),
                                  par["cmsis_trig"])
    P = core.process_noise(P, ca.SX(1), tick, par.noise())
    predicted = ca.vertcat(pos, vel, q, *core.pack_upper(P), x[55:58], x[58] + ca.floor(h * 1000.0 + 0.5))
    return ca.if_else(h > 0, predicted, x[0:59])


def _correct(x: ca.SX, u: ca.SX, par: _Params, slots: int, anchors: int) -> tuple[ca.SX, ...]:
    """The updates of this point on the prior ``x`` and the finalisation: ``(pos, vel, q,
    P, outlier, nis, dof, rejected)``."""
    est = ca.vertcat(x[0:6], ca.SX.zeros(3))
    q, P = x[6:10], core.unpack_upper(x[10:55])
    outlier = core.OutlierState(x[55], x[56], x[57])
    now, std, tdoa = x[58], par["uwb.std"], par["uwb.mode"] > 0.5
    nis, dof, rejected = ca.SX(0), ca.SX(0), ca.SX(0)
    for j in range(1, slots + 1):
        z, has = u[5 + j], u[5 + slots + j] > 0.5
        a = par.anchor(par[f"uwb.a.{j}"], anchors)
        b = par.anchor(par[f"uwb.b.{j}"], anchors)
        rng, h_rng = core.range_model(est[0:3], a)
        diff, h_td, defined = core.tdoa_model(est[0:3], a, b)
        error = ca.if_else(tdoa, z - diff, z - rng)
        h = ca.if_else(tdoa, h_td, h_rng)
        filtered, good = core.tdoa_outlier(outlier, z, a, b, error, std, now)
        use_tdoa = ca.logic_and(has, ca.logic_and(tdoa, defined))
        outlier = core.OutlierState(*(ca.if_else(use_tdoa, new, old) for new, old in (
            (filtered.integrator, outlier.integrator), (filtered.open, outlier.open),
            (filtered.last_ms, outlier.last_ms))))
        used = ca.logic_and(has, ca.if_else(tdoa, ca.logic_and(defined, good > 0.5), 1))
        est_new, P_new, s = core.scalar_update(est, P, h, error, std)
        est = ca.if_else(used, est_new, est)
        P = ca.if_else(used, P_new, P)
        nis += ca.if_else(used, error * error / s, 0.0)
        dof += ca.if_else(used, 1.0, 0.0)
        rejected += ca.if_else(ca.logic_and(has, ca.logic_not(used)), 1.0, 0.0)
    q, P = core.finalize(q, est[6:9], P, par["cmsis_trig"])
    return est[0:3], est[3:6], q, P, outlier, nis, dof, rejected


def _posterior(corrected: tuple[ca.SX, ...], prior: ca.SX, h: ca.SX) -> ca.SX:
    """The next state: this point's posterior and the step ``h`` to the next point."""
    pos, vel, q, P, outlier, *_ = corrected
    return ca.vertcat(pos, vel, q, *core.pack_upper(P), outlier.integrator, outlier.open,
                      outlier.last_ms, prior[58], h)


def _outputs(corrected: tuple[ca.SX, ...]) -> ca.SX:
    pos, vel, q, P, _outlier, nis, dof, rejected = corrected
    R = core.rotation(q)
    std = [ca.sqrt(P[i, i]) for i in range(9)]
    return ca.vertcat(pos, R @ vel, q, vel, *std[0:3], *std[6:9], nis, dof, rejected)


def _init(par: _Params) -> ca.SX:
    pos = ca.vertcat(*(par[f"init_pos.{a}"] for a in _AXES))
    var = ca.vertcat(*(par[n] ** 2 for n in ("std_init_pos_xy", "std_init_pos_xy", "std_init_pos_z",
                                             "std_init_vel", "std_init_vel", "std_init_vel",
                                             "std_init_att_rp", "std_init_att_rp",
                                             "std_init_att_yaw")))
    return ca.vertcat(pos, ca.SX.zeros(3), _initial_quaternion(par), *core.pack_upper(ca.diag(var)),
                      0.0, 1.0, -core.INTEGRATOR_SIZE / 10, 0.0, 0.0)


def cf_ekf_model(*, slots: int = 8, anchors: int = 8) -> DiscreteModel:
    """The Crazyflie's EKF (module docstring) for ``slots`` measurement slots and
    ``anchors`` anchors, as a :class:`DiscreteModel` named ``cf_ekf_m<slots>_a<anchors>``.

    Raises:
        ValueError: on ``slots`` or ``anchors`` < 1.
    """
    if slots < 1 or anchors < 1:
        raise ValueError(f"'slots' and 'anchors' must be >= 1 (got {slots}, {anchors})")
    states, inputs, outputs, params = _variables(slots, anchors)
    x, u, p = (ca.SX.sym(n, len(v)) for n, v in (("x", states), ("u", inputs), ("p", params)))
    h = ca.SX.sym("h")
    par = _Params(p, params)
    prior = _prior(x, u, par)
    corrected = _correct(prior, u, par, slots, anchors)
    name = f"cf_ekf_m{slots}_a{anchors}"
    return DiscreteModel(
        name=name,
        description=f"The Crazyflie's error-state EKF (kalman_core, firmware 2a18fc29) with "
                    f"{slots} UWB measurement slots (TWR or TDoA) to {anchors} anchors",
        states=states, inputs=inputs, outputs=outputs, parameters=params,
        update=ca.Function(f"{name}_update", [x, u, p, h], [_posterior(corrected, prior, h)],
                           ["x", "u", "p", "h"], ["x_next"]),
        output=ca.Function(f"{name}_output", [x, u, p], [_outputs(corrected)], ["x", "u", "p"], ["y"]),
        init=ca.Function(f"{name}_init", [p], [_init(par)], ["p"], ["x0"]),
    )
