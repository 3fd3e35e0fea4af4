"""The ``crazyflie`` plant: a Crazyflie 2.1 flying the stock firmware, as a ContinuousModel.

Inside one FMU (docs/quadcopter.md, "The ``crazyflie`` plant: the stock firmware"):

* the **base station's half** of the chain (:mod:`._cf_base_station`): the NI command
  ``a_cmd`` → the cflib setpoint of the chosen ``setpoint_interface``;
* the **firmware** at its own rates (:mod:`._cf_controller`, :mod:`._cf_firmware`): the
  sensors' 2-pole low-pass filters at 1 kHz, ``controller_pid`` (attitude and rate PIDs at
  500 Hz, velocity PIDs at 100 Hz), the legacy mixer, battery compensation and capping at
  1 kHz, as a discrete update after every 1 ms integration sub-step (the stabilizer step
  counted by a state modulo 10);
* the **vehicle**: rigid body (as the ``quadcopter`` plant: ENU, quaternion, full inertia
  tensor, linear rotor drag on the airspeed), the 8-bit motor PWM → motor voltage → the
  firmware's cubic thrust fit → the rotor speed it needs, rotor-speed dynamics with thrust
  from drone-models' RPM curve (thrust ≈ ∝ ω²), yaw torque ``thrust2torque · T``.

The estimator is ideal: the controller reads the true attitude, position and velocity and
the filtered gyroscope, noise-free (the firmware's gyro bias calibration assumed perfect)
unless ``fw_gyro_noise`` = 1 (its bias and white noise at 1 kHz, :mod:`._cf_noise`).
Ports are those of every built-in plant (``a_cmd.*``, ``yaw_cmd``, ``wind.*``,
``motors_off``; ``pos``, ``vel``, ``q``, ``omega``, ``thrust.1..4``, ``imu.acc.*``,
``imu.gyro.*``: here the firmware's filtered readings plus the IMU noise), and ``pwm.1..4``
(the motor commands, 0..65535).  ``motors_off = 1`` stops the motors (PWM 0).  The
input ``setpoint_count`` (written by the command link) drives the supervisor's commander
watchdog (:mod:`._cf_supervisor`): level after 500 ms without a setpoint, motors off after
2 s; at its start value −1 the watchdog is silent.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ._cf_base_station import attitude_setpoint, firmware_setpoint, yaw_rate_command
from ._cf_controller import CONTROLLER_MEMORY_NAMES, ControllerSymbols, controller_reset, controller_tick
from ._cf_firmware import (
    battery_compensation,
    lpf2p_apply,
    lpf2p_coefficients,
    lpf2p_steady_state,
    motor_thrust_from_voltage,
    power_cap,
    pwm_duty,
)
from ._cf_noise import gyro_noise_seed, minstd_normals
from ._cf_params import CRAZYFLIE_PARAMETER_NAMES, CrazyflieParams, crazyflie_parameter_table
from ._cf_supervisor import SUPERVISOR_STATE_NAMES, supervisor_initial, supervisor_tick
from ._imu import IMU_NOISE_STATE_NAMES, IMU_OUTPUT_NAMES, imu_output_variables, imu_state_variables
from ._inner_loop import MOTOR_X_SIGN, MOTOR_Y_SIGN, MOTOR_YAW_SIGN
from ._rotations import quat_derivative, quat_from_yaw, quat_normalise, quat_to_rotmat
from ._spec import ContinuousModel, NoiseStates, Variable

__all__ = ["CRAZYFLIE_INPUT_NAMES", "CRAZYFLIE_OUTPUT_NAMES", "CRAZYFLIE_STATE_NAMES", "FirmwareFunctions",
           "IMU_MEAN_OUTPUT_NAMES",
           "TICK", "crazyflie_model", "crazyflie_step_function", "firmware_attitude", "firmware_functions",
           "rotor_speed_for_thrust"]

TICK = 1e-3  # s: the firmware's main loop (RATE_MAIN_LOOP = 1 kHz): the FMU's integration step
_VEC = ("x", "y", "z")
_DEG = 180.0 / ca.pi
CRAZYFLIE_INPUT_NAMES = ("a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd", "wind.x", "wind.y", "wind.z",
                         "motors_off", *(f"est.{s}.{c}" for s in ("pos", "vel") for c in "xyz"),
                         "est.q.w", "est.q.x", "est.q.y", "est.q.z", "setpoint_count")
_SETPOINT_COUNT = CRAZYFLIE_INPUT_NAMES.index("setpoint_count")
_BODY_NAMES = (*(f"pos.{c}" for c in _VEC), *(f"vel.{c}" for c in _VEC), "q.w", "q.x", "q.y", "q.z",
               *(f"omega.{c}" for c in _VEC), *(f"rotor.{k}" for k in range(1, 5)))
# the firmware estimator's 10 ms prediction window (estimator_kalman.c, PREDICT_RATE 100 Hz):
# the readings' sum over the window so far, then the last complete window's mean
_WINDOW = 10
_WINDOW_NAMES = (*(f"fw.imu_sum.{s}.{c}" for s in ("gyro", "acc") for c in _VEC),
                 *(f"fw.imu_mean.{s}.{c}" for s in ("gyro", "acc") for c in _VEC))
_FW_NAMES = ("fw.tick", *(f"fw.gyro_lpf.{c}.{k}" for c in _VEC for k in (1, 2)),
             *(f"fw.acc_lpf.{c}.{k}" for c in _VEC for k in (1, 2)),
             *(f"fw.gyro.{c}" for c in _VEC), *(f"fw.acc.{c}" for c in _VEC), *CONTROLLER_MEMORY_NAMES,
             *(f"base.velocity.{c}" for c in _VEC), *(f"pwm.{k}" for k in range(1, 5)),
             *SUPERVISOR_STATE_NAMES, "fw.rng", *_WINDOW_NAMES)
CRAZYFLIE_STATE_NAMES = (*_BODY_NAMES, *_FW_NAMES, *IMU_NOISE_STATE_NAMES)
_NB = len(_BODY_NAMES)
_IX = {n: i for i, n in enumerate(CRAZYFLIE_STATE_NAMES)}
_NX = len(CRAZYFLIE_STATE_NAMES)
_NOISE0 = _IX[IMU_NOISE_STATE_NAMES[0]]
IMU_MEAN_OUTPUT_NAMES = tuple(n.replace("imu.", "imu_mean.", 1) for n in IMU_OUTPUT_NAMES)
CRAZYFLIE_OUTPUT_NAMES = (*_BODY_NAMES[:13], *(f"thrust.{k}" for k in range(1, 5)), *IMU_OUTPUT_NAMES,
                          *(f"pwm.{k}" for k in range(1, 5)), *IMU_MEAN_OUTPUT_NAMES)


def _sl(x: ca.SX, first: str, n: int) -> ca.SX:
    k = _IX[first]
    return x[k:k + n]


def _params(p: ca.SX) -> dict[str, ca.SX]:
    return {name: p[i] for i, name in enumerate(CRAZYFLIE_PARAMETER_NAMES)}


def _vec(par: dict[str, ca.SX], name: str, comps: tuple[str, ...] = _VEC) -> ca.SX:
    return ca.vertcat(*(par[f"{name}.{c}"] for c in comps))


def _inertia(par: dict[str, ca.SX]) -> ca.SX:
    xx, yy, zz = (par[f"inertia.{c}"] for c in ("xx", "yy", "zz"))
    xy, xz, yz = (par[f"inertia_products.{c}"] for c in ("xy", "xz", "yz"))
    return ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz), ca.horzcat(xz, yz, zz))


def rotor_speed_for_thrust(thrust: ca.SX, c1: ca.SX, c2: ca.SX) -> ca.SX:
    """The rotor speed [rpm] of thrust ``thrust`` [N] on the curve ``T = c1 w + c2 w²``
    (its larger root; 0 for no thrust)."""
    w = (-c1 + ca.sqrt(c1 * c1 + 4.0 * c2 * ca.fmax(thrust, 0.0))) / (2.0 * c2)
    return ca.if_else(thrust > 0, w, 0.0)


def _rotor_thrust(w: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    return ca.fmax(par["rpm2thrust_1"] * w + par["rpm2thrust_2"] * w * w, 0.0)


def _rotor_command(pwm: ca.SX, par: dict[str, ca.SX], quantise: bool) -> ca.SX:
    """The rotor speed each PWM value drives to [rpm]: duty → motor voltage → the firmware's
    thrust fit → the speed of that thrust on drone-models' curve."""
    voltage = pwm_duty(pwm, par["motor_pwm_bits"], quantise=quantise) * par["battery_voltage"]
    thrust = ca.fmax(motor_thrust_from_voltage(_vec(par, "vmotor2thrust", ("0", "1", "2", "3")),
                                               voltage), 0.0)
    return rotor_speed_for_thrust(thrust, par["rpm2thrust_1"], par["rpm2thrust_2"])


def _rotor_rate(w: ca.SX, w_cmd: ca.SX, par: dict[str, ca.SX], symmetric: bool = False) -> ca.SX:
    """drone-models' rotor dynamics: ``w' = k1 (w_c − w) + k2 (w_c² − w²)``, speed-up and
    slow-down coefficients apart (``symmetric``: their mean, the slope a linearisation about
    ``w = w_c`` sees from both sides)."""
    up = par["rotor_up_1"] * (w_cmd - w) + par["rotor_up_2"] * (w_cmd * w_cmd - w * w)
    down = par["rotor_down_1"] * (w_cmd - w) + par["rotor_down_2"] * (w_cmd * w_cmd - w * w)
    return 0.5 * (up + down) if symmetric else ca.if_else(w_cmd > w, up, down)


def _wrench(thrust: ca.SX, par: dict[str, ca.SX]) -> tuple[ca.SX, ca.SX]:
    """Collective thrust [N] and body torque (3,) [N.m] of the four motor thrusts."""
    a = par["arm"] / ca.sqrt(2.0)
    tau = ca.vertcat(sum(a * y * t for y, t in zip(MOTOR_Y_SIGN, ca.vertsplit(thrust))),
                     sum(-a * x * t for x, t in zip(MOTOR_X_SIGN, ca.vertsplit(thrust))),
                     sum(par["thrust2torque"] * c * t for c, t in zip(MOTOR_YAW_SIGN, ca.vertsplit(thrust))))
    return ca.sum1(thrust), tau


def _drag_acc(rot: ca.SX, vel: ca.SX, wind: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    """Body-frame drag acceleration (3,) on the airspeed."""
    drag = ca.vertcat(par["drag_xy"], par["drag_xy"], par["drag_z"])
    return -drag * (rot.T @ (vel - wind))


def _body_rhs(x: ca.SX, u: ca.SX, par: dict[str, ca.SX], quantise: bool = True) -> ca.SX:
    vel, q, omega, w = x[3:6], x[6:10], x[10:13], x[13:17]
    rot = quat_to_rotmat(quat_normalise(q))
    thrust = _rotor_thrust(w, par)
    f, tau = _wrench(thrust, par)
    acc = rot @ (ca.vertcat(0.0, 0.0, f / par["mass"]) + _drag_acc(rot, vel, u[4:7], par)) \
        - ca.vertcat(0.0, 0.0, par["gravity"])
    inertia = _inertia(par)
    omega_dot = ca.solve(inertia, tau - ca.cross(omega, inertia @ omega))
    w_dot = _rotor_rate(w, _rotor_command(_sl(x, "pwm.1", 4), par, quantise), par, symmetric=not quantise)
    return ca.vertcat(vel, acc, quat_derivative(q, omega), omega_dot, w_dot)


def firmware_attitude(q: ca.SX) -> ca.SX:
    """The estimator's attitude (kalman_core.c ``kalmanCoreExternalizeState``) [deg]:
    (roll, pitch, yaw) ZYX Euler angles of the unit quaternion ``q`` (w, x, y, z), pitch
    with the firmware's legacy sign (positive nose up)."""
    w, a, b, c = q[0], q[1], q[2], q[3]
    yaw = ca.atan2(2 * (a * b + w * c), w * w + a * a - b * b - c * c)
    pitch = ca.asin(ca.fmin(ca.fmax(-2 * (a * c - w * b), -1.0), 1.0))
    roll = ca.atan2(2 * (b * c + w * a), w * w - a * a - b * b + c * c)
    return ca.vertcat(roll, -pitch, yaw) * _DEG


def _specific_force(x: ca.SX, u: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    """What the accelerometer senses (3,) [m/s2], body frame: thrust and drag over mass."""
    rot = quat_to_rotmat(quat_normalise(x[6:10]))
    f, _ = _wrench(_rotor_thrust(x[13:17], par), par)
    return ca.vertcat(0.0, 0.0, f / par["mass"]) + _drag_acc(rot, x[3:6], u[4:7], par)


def _filters(par: dict[str, ca.SX]) -> tuple[tuple[ca.SX, ...], tuple[ca.SX, ...]]:
    return (lpf2p_coefficients(1000.0, par["gyro_lpf_cutoff"]),
            lpf2p_coefficients(1000.0, par["acc_lpf_cutoff"]))


def _gyro_noise(x: ca.SX, par: dict[str, ca.SX], quantise: bool, drawn: bool = True) -> tuple[ca.SX, ca.SX]:
    """``(the gyroscope's bias and white noise this tick (3,) [rad/s], the generator's next
    state)``: 0 unless ``fw_gyro_noise`` (and without ``quantise``: a linearisation's model);
    not ``drawn``: 0 and the generator's state kept (the FMU's tick with ``fw_gyro_noise`` 0)."""
    if not drawn:
        return ca.SX.zeros(3), x[_IX["fw.rng"]]
    rng, normals = minstd_normals(x[_IX["fw.rng"]])
    on = par["fw_gyro_noise"] if quantise else 0.0
    return on * (_vec(par, "imu_gyro_bias") + par["imu_gyro_noise_density"] / ca.sqrt(TICK) * normals), rng


def _sense(x: ca.SX, u: ca.SX, par: dict[str, ca.SX], quantise: bool = True,
           drawn: bool = True) -> tuple[ca.SX, ca.SX, ca.SX]:
    """sensors_bmi088_bmp3xx.c at one tick: ``(new filter states (12,): gyro then
    accelerometer delays, new readings (6,): gyro [deg/s], specific force [m/s2], the noise
    generator's next state)``, each axis through its 2-pole low-pass (the firmware filters
    in deg/s and g; the filter is linear, so filtering the SI specific force is the same);
    the gyroscope with its noise when ``fw_gyro_noise`` is 1 (``drawn``: :func:`_gyro_noise`)."""
    g_coef, a_coef = _filters(par)
    noise, rng = _gyro_noise(x, par, quantise, drawn)
    gyro = (x[10:13] + noise) * _DEG
    force = _specific_force(x, u, par)
    g_out, a_out, g_delay, a_delay = [], [], [], []
    for k, c in enumerate(_VEC):
        y, d = lpf2p_apply(g_coef, _sl(x, f"fw.gyro_lpf.{c}.1", 2), gyro[k])
        g_out.append(y)
        g_delay.append(d)
        y, d = lpf2p_apply(a_coef, _sl(x, f"fw.acc_lpf.{c}.1", 2), force[k])
        a_out.append(y)
        a_delay.append(d)
    return ca.vertcat(*g_delay, *a_delay), ca.vertcat(*g_out, *a_out), rng


def _controller_inputs(x: ca.SX, u: ca.SX, par: dict[str, ca.SX], quantise: bool = True,
                       drawn: bool = True) -> tuple[ca.SX, ...]:
    """At the present state: ``(step, new filter delays (12,), new readings (6,), new velocity
    setpoint (3,), firmware setpoint (7,), firmware state (9,), the noise generator's next
    state)`` of this tick (``drawn``: :func:`_gyro_noise`)."""
    delays, readings, rng = _sense(x, u, par, quantise, drawn)
    # the est.* inputs instead of the true state (not while est.q is 0: no estimate yet)
    external = ca.logic_and(par["state_estimate"] > 0.5, ca.sumsqr(u[14:18]) > 0)
    pose = ca.if_else(external, u[8:18], ca.vertcat(x[0:6], x[6:10]))
    att = firmware_attitude(quat_normalise(pose[6:10]))
    yaw = att[2] / _DEG
    yawrate = yaw_rate_command(yaw, u[3], par["base_yaw_gain"])
    v_max = par["base_velocity_max"]
    v_sp = ca.fmin(ca.fmax(_sl(x, "base.velocity.x", 3) + u[0:3] * TICK, -v_max), v_max)
    roll, pitch, thrust = attitude_setpoint(u[0:3], yaw, mass=par["mass"], gravity=par["gravity"],
                                            thrust_max=par["thrust_max"], tilt_max=par["base_tilt_max"],
                                            quantise=quantise,
                                            # the trim makes up for the PWM floor's mean loss: a
                                            # linearisation's unit-gain floor loses nothing
                                            trim=par["base_thrust_trim"] if quantise else 0.0)
    sp = firmware_setpoint(velocity_interface=par["setpoint_interface"], roll=roll, pitch=pitch,
                           yawrate=yawrate, thrust=thrust, velocity=v_sp)
    return x[_IX["fw.tick"]], delays, readings, v_sp, sp, ca.vertcat(att, pose[0:6]), rng


def _motor_pwm(motors: ca.SX, par: dict[str, ca.SX], quantise: bool = True) -> ca.SX:
    """stabilizer.c ``controlMotors`` after the mixer: battery compensation, then the cap."""
    coeffs = _vec(par, "vmotor2thrust", ("0", "1", "2", "3"))
    return power_cap(ca.vertcat(*(battery_compensation(motors[k], par["battery_voltage"], coeffs,
                                                       par["thrust_max"], par["thrust_min"],
                                                       quantise=quantise) for k in range(4))))


def _tick(x: ca.SX, u: ca.SX, par: dict[str, ca.SX], c: ControllerSymbols, drawn: bool = True,
          rates: tuple[bool | None, bool | None] = (None, None)) -> ca.SX:
    """The firmware's stabilizer step at the present state (sensors, the base station's
    setpoint, ``controllerPid``, mixer, battery compensation, cap): the new states after the
    body's (``drawn``: :func:`_gyro_noise`; ``rates``: :func:`controller_tick`)."""
    return _ticks(x, u, par, c, drawn, (rates,))[0]


def _ticks(x: ca.SX, u: ca.SX, par: dict[str, ca.SX], c: ControllerSymbols, drawn: bool,
           phases: tuple[tuple[bool | None, bool | None], ...]) -> list[ca.SX]:
    """:func:`_tick` for each ``rates`` of ``phases`` (what they share built once)."""
    step, delays, readings, v_sp, sp, state, rng = _controller_inputs(x, u, par, c.quantise, drawn)
    sup, level, off = supervisor_tick(_sl(x, SUPERVISOR_STATE_NAMES[0], 4), u[_SETPOINT_COUNT])
    sp = ca.vertcat(ca.if_else(level, ca.SX.zeros(3), sp[0:3]), sp[3:7])  # level out: roll, pitch, yaw rate 0
    memory = _sl(x, CONTROLLER_MEMORY_NAMES[0], len(CONTROLLER_MEMORY_NAMES))
    window = _window(x, step, readings)
    out = []
    for rates in phases:
        new_memory, _, motors, _ = controller_tick(memory, step, sp, state, readings[0:3], c, level, rates)
        pwm = (1.0 - u[7]) * _motor_pwm(motors, par, c.quantise)  # motors_off: the motors stop
        pwm = (1.0 - off) * pwm  # the supervisor's motorsStop
        out.append(ca.vertcat(ca.fmod(step + 1.0, 10.0), delays, readings, new_memory, v_sp, pwm, sup, rng,
                              window))
    return out


def _window(x: ca.SX, step: ca.SX, readings: ca.SX) -> ca.SX:
    """The prediction window's new states (12,): the sum of this tick's readings (gyro
    [deg/s], specific force [m/s2]) and those of the window so far (restarted at stabilizer
    step 1, the first tick after a prediction), and the mean of the window just completed
    at step 0 (the firmware's imuAccumulate, then the mean its prediction takes)."""
    total = ca.if_else(ca.fabs(step - 1.0) < 0.5, readings, _sl(x, _WINDOW_NAMES[0], 6) + readings)
    mean = ca.if_else(ca.fabs(step) < 0.5, total / _WINDOW, _sl(x, _WINDOW_NAMES[6], 6))
    return ca.vertcat(total, mean)


@dataclass(frozen=True, slots=True)
class FirmwareFunctions:
    """CasADi functions of the crazyflie plant's firmware part (``p`` the plant's parameter
    vector, :data:`CRAZYFLIE_PARAMETER_NAMES` order):

    * ``controller``: ``(memory, step, setpoint, state, gyro, p) -> (memory, control, motors,
      pid_outputs)``, one ``controllerPid`` call and the legacy mixer (:func:`controller_tick`);
    * ``inputs``: ``(x, u, p) -> (step, setpoint, state, gyro)``: what the FMU's tick feeds
      the controller at plant state ``x`` and inputs ``u`` (the base station's setpoint, the
      ideal estimator's state, the filtered gyro);
    * ``pwm``: ``(motors, p) -> pwm``: battery compensation and cap (motors.c, stabilizer.c).
    """

    controller: ca.Function
    inputs: ca.Function
    pwm: ca.Function


def firmware_functions() -> FirmwareFunctions:
    """The :class:`FirmwareFunctions` of the crazyflie plant."""
    p = ca.SX.sym("p", len(CRAZYFLIE_PARAMETER_NAMES))
    par = _params(p)
    mem = ca.SX.sym("memory", len(CONTROLLER_MEMORY_NAMES))
    step, sp, st, gyro = ca.SX.sym("step"), ca.SX.sym("setpoint", 7), ca.SX.sym("state", 9), ca.SX.sym("gyro", 3)
    new, control, motors, pid = controller_tick(mem, step, sp, st, gyro, ControllerSymbols.of(par))
    controller = ca.Function("controller_tick", [mem, step, sp, st, gyro, p], [new, control, motors, pid],
                             ["memory", "step", "setpoint", "state", "gyro", "p"],
                             ["memory_next", "control", "motors", "pid_outputs"])
    x, u = ca.SX.sym("x", _NX), ca.SX.sym("u", len(CRAZYFLIE_INPUT_NAMES))
    step_x, _, readings, _, sp_x, st_x, _ = _controller_inputs(x, u, par)
    inputs = ca.Function("controller_inputs", [x, u, p], [step_x, sp_x, st_x, readings[0:3]],
                         ["x", "u", "p"], ["step", "setpoint", "state", "gyro"])
    m = ca.SX.sym("motors", 4)
    pwm = ca.Function("motor_pwm", [m, p], [_motor_pwm(m, par)], ["motors", "p"], ["pwm"])
    return FirmwareFunctions(controller=controller, inputs=inputs, pwm=pwm)


def _imu_out(x: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    """``imu.acc.*`` [m/s2], ``imu.gyro.*`` [rad/s]: the firmware's filtered readings of the
    last tick, plus bias and the per-step noise (:mod:`._imu`)."""
    noise = _sl(x, IMU_NOISE_STATE_NAMES[0], 6)
    acc = _sl(x, "fw.acc.x", 3) + _vec(par, "imu_acc_bias") + par["imu_acc_noise_density"] * noise[0:3]
    # with fw_gyro_noise the firmware's reading carries the gyroscope's bias and noise already
    gyro = _sl(x, "fw.gyro.x", 3) / _DEG + (1.0 - par["fw_gyro_noise"]) * (
        _vec(par, "imu_gyro_bias") + par["imu_gyro_noise_density"] * noise[3:6])
    return ca.vertcat(acc, gyro)


def _imu_mean_out(x: ca.SX, par: dict[str, ca.SX]) -> ca.SX:
    """``imu_mean.acc.*``, ``imu_mean.gyro.*``: as :func:`_imu_out` with the firmware's
    readings averaged over its last 10 ms prediction window instead of the last tick's (what
    the firmware's EKF predicts with: estimator_kalman.c accumulates every 1 kHz sample), the
    specific force divided by the firmware's accelerometer scale (sensors_bmi088_bmp3xx.c
    ``processAccScale``: |reading| / g at rest, level, before take-off; 1 without a bias)."""
    noise = _sl(x, IMU_NOISE_STATE_NAMES[0], 6)
    mean = _sl(x, _WINDOW_NAMES[6], 6)
    bias = _vec(par, "imu_acc_bias")
    scale = ca.norm_2(bias + ca.vertcat(0.0, 0.0, par["gravity"])) / par["gravity"]
    acc = (mean[3:6] + bias + par["imu_acc_noise_density"] * noise[0:3]) / scale
    gyro = mean[0:3] / _DEG + (1.0 - par["fw_gyro_noise"]) * (
        _vec(par, "imu_gyro_bias") + par["imu_gyro_noise_density"] * noise[3:6])
    return ca.vertcat(acc, gyro)


def _initial_state(p: ca.SX, quantise: bool = True) -> ca.SX:
    """Hover at the initial position: rotors at the speed of m g / 4, the filters settled,
    the controller reinitialised with the velocity-z integral at the hover thrust, then the
    firmware's step 0 at that state (its PWM drives the first sub-step)."""
    par = _params(p)
    c = ControllerSymbols.of(par, quantise=quantise)
    q0 = quat_from_yaw(par["init_yaw"])
    hover = par["mass"] * par["gravity"] / 4.0
    w0 = rotor_speed_for_thrust(hover, par["rpm2thrust_1"], par["rpm2thrust_2"])
    body = ca.vertcat(_vec(par, "init_pos"), _vec(par, "init_vel"), q0, ca.SX.zeros(3), w0, w0, w0, w0)
    g_coef, a_coef = _filters(par)
    g_force = par["gravity"]
    delays = ca.vertcat(*(lpf2p_steady_state(g_coef, 0.0) for _ in _VEC),
                        lpf2p_steady_state(a_coef, 0.0), lpf2p_steady_state(a_coef, 0.0),
                        lpf2p_steady_state(a_coef, g_force))
    readings = ca.vertcat(0.0, 0.0, 0.0, 0.0, 0.0, g_force)
    memory = controller_reset(ca.vertcat(firmware_attitude(q0), body[0:6]))
    hover_cmd = hover / par["thrust_max"] * 65535.0
    k = CONTROLLER_MEMORY_NAMES.index("fw.pid.vz.integ")
    memory[k] = (hover_cmd - par["thrust_base"]) / (1000.0 * par["vz_ki"])
    x = ca.vertcat(body, 0.0, delays, readings, memory, _vec(par, "init_vel"), ca.SX.zeros(4),
                   supervisor_initial(0.0), gyro_noise_seed(par["imu_seed"]), _WINDOW * readings, readings,
                   ca.SX.zeros(_NX - _NOISE0))
    u0 = ca.SX.zeros(len(CRAZYFLIE_INPUT_NAMES))
    fw = _tick(x, u0, par | {"fw_gyro_noise": 0.0}, c)  # the settled, noise-free sensors
    # keep the settled sensors and the velocity setpoint; take the tick's memory and PWM
    mem0, mem1 = _IX[CONTROLLER_MEMORY_NAMES[0]] - _NB, _IX["base.velocity.x"] - _NB
    pwm0 = _IX["pwm.1"] - _NB
    return ca.vertcat(body, fw[0], x[_NB + 1:_NB + mem0], fw[mem0:mem1], x[_NB + mem1:_NB + pwm0],
                      fw[pwm0:pwm0 + 4], supervisor_initial(), gyro_noise_seed(par["imu_seed"]),
                      _WINDOW * readings, readings, ca.SX.zeros(_NX - _NOISE0))


def _functions(np_: int) -> tuple[ca.Function, ...]:
    nu = len(CRAZYFLIE_INPUT_NAMES)
    x, u, p, dt = ca.SX.sym("x", _NX), ca.SX.sym("u", nu), ca.SX.sym("p", np_), ca.SX.sym("dt")
    par = _params(p)
    xdot = ca.vertcat(_body_rhs(x, u, par), ca.SX.zeros(_NX - _NB))
    ode = ca.Function("crazyflie_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    thrust = _rotor_thrust(x[13:17], par)
    y = ca.vertcat(x[0:6], quat_normalise(x[6:10]), x[10:13], thrust, _imu_out(x, par),
                   _sl(x, "pwm.1", 4), _imu_mean_out(x, par))
    output = ca.Function("crazyflie_output", [x, u, p], [y], ["x", "u", "p"], ["y"])
    init = ca.Function("crazyflie_init", [p], [_initial_state(p)], ["p"], ["x0"])
    xp = ca.vertcat(x[0:6], quat_normalise(x[6:10]), x[10:_NX])
    project = ca.Function("crazyflie_project", [x], [xp], ["x"], ["x_projected"])
    return ode, output, init, project, _update(x, u, p, dt)


# the tick's variants by the firmware loops it runs: (500 Hz attitude, 100 Hz velocity)
_RATE_PHASES = ((False, False), (True, False), (True, True))


def _update(x: ca.SX, u: ca.SX, p: ca.SX, dt: ca.SX) -> ca.Function:
    """The FMU's tick ``(x, u, p, dt) -> x``: a branch the generated C takes at run time
    (CasADi's short-circuiting ``Function.conditional``: MX over SX functions) among six
    variants: with ``fw_gyro_noise`` 0 without the noise generator (its 4 draws, 2
    logarithms and 3 sines and cosines were a third of the tick's time; the generator's state
    is kept), else with it; and by the stabilizer step ``fw.tick`` the loops it runs (a 1 kHz
    tick only, also the 500 Hz attitude loops at even steps, also the 100 Hz velocity loops
    at step 0): an SX ``if_else`` evaluates both sides, so one tick would run every loop and
    select.  Each variant gives the bits the one tick with every select gives."""
    par = _params(p)
    c = ControllerSymbols.of(par)
    # dt, the sub-step, is the tick period TICK here: the FMU fixes its integration step at it
    branches = [ca.Function(f"crazyflie_tick_{name}_{k}", [x, u, p, dt],
                            ca.cse([ca.vertcat(x[0:_NB], fw, x[_NOISE0:_NX]) + 0.0 * dt]))
                for name, drawn in (("quiet", False), ("noisy", True))
                for k, fw in enumerate(_ticks(x, u, par, c, drawn, _RATE_PHASES))]
    tick = ca.Function.conditional("crazyflie_tick", branches[:-1], branches[-1])
    xm, um, pm, dtm = (ca.MX.sym(n, v.numel()) for n, v in zip(("x", "u", "p", "dt"), (x, u, p, dt)))
    step = xm[_IX["fw.tick"]]
    # as controller_tick's conditions: fmod(step, 2) == 0 and fmod(step, 10) == 0
    phase = ca.if_else(ca.fmod(step, 10.0) == 0, 2.0, ca.if_else(ca.fmod(step, 2.0) == 0, 1.0, 0.0))
    noisy = pm[CRAZYFLIE_PARAMETER_NAMES.index("fw_gyro_noise")] != 0
    x_next = tick(3.0 * noisy + phase, xm, um, pm, dtm)
    return ca.Function("crazyflie_update", [xm, um, pm, dtm], [x_next], ["x", "u", "p", "dt"], ["x_next"])


def crazyflie_step_function(*, substeps: int, quantise: bool = True) -> tuple[ca.Function, ca.Function]:
    """``(step, init)``: ``step(x, u, p) -> x`` over ``substeps`` ticks exactly as the FMU
    advances (RK4 sub-step of :data:`TICK`, projection, the firmware's tick) and ``init(p) ->
    x0``; ``quantise`` False gives the model a linearisation needs: every float → integer
    conversion and the PWM timer's resolution replaced by identities (a quantiser's derivative
    is 0), the rotors' speed-up and slow-down rates by their mean (their law has a kink at
    the equilibrium, ``w = w_c``), and the base station's ``base_thrust_trim`` dropped (it
    makes up for the PWM floor's mean loss, which the identity does not have)."""
    nu = len(CRAZYFLIE_INPUT_NAMES)
    x, u, p = ca.SX.sym("x", _NX), ca.SX.sym("u", nu), ca.SX.sym("p", len(CRAZYFLIE_PARAMETER_NAMES))
    par = _params(p)

    def f(z: ca.SX) -> ca.SX:
        return ca.vertcat(_body_rhs(z, u, par, quantise), ca.SX.zeros(_NX - _NB))

    k1 = f(x)
    k2 = f(x + 0.5 * TICK * k1)
    k3 = f(x + 0.5 * TICK * k2)
    k4 = f(x + TICK * k3)
    z = x + TICK / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    z = ca.vertcat(z[0:6], quat_normalise(z[6:10]), z[10:_NX])
    z = ca.vertcat(z[0:_NB], _tick(z, u, par, ControllerSymbols.of(par, quantise=quantise)), z[_NOISE0:_NX])
    sub = ca.Function("crazyflie_substep", [x, u, p], [z])
    xm, um, pm = ca.MX.sym("x", _NX), ca.MX.sym("u", nu), ca.MX.sym("p", len(CRAZYFLIE_PARAMETER_NAMES))
    out = xm
    for _ in range(substeps):
        out = sub(out, um, pm)
    step = ca.Function("crazyflie_step", [xm, um, pm], [out], ["x", "u", "p"], ["x_next"])
    init = ca.Function("crazyflie_init", [p], [_initial_state(p, quantise)], ["p"], ["x0"])
    return step, init


_UNITS = {"pos": "m", "vel": "m/s", "q": "1", "omega": "rad/s", "rotor": "rpm"}


def _state_variables(x0: list[float]) -> tuple[Variable, ...]:
    out = []
    for name, start in zip(CRAZYFLIE_STATE_NAMES, x0):
        head = name.split(".")[0]
        unit = _UNITS.get(head, "1")
        out.append(Variable(name, unit, float(start), _STATE_DESCRIPTIONS.get(head, "firmware memory")))
    return tuple(out)


_STATE_DESCRIPTIONS = {"pos": "position, world frame ENU", "vel": "velocity, world frame ENU",
                       "q": "attitude quaternion body to world", "omega": "body angular rate",
                       "rotor": "rotor speed (1 front-right, 2 rear-right, 3 rear-left, 4 front-left)",
                       "fw": "firmware memory (firmware units)",
                       "base": "base station: velocity setpoint sent (world, m/s)",
                       "pwm": "motor PWM command 0..65535 (held for the tick)",
                       "sup": "supervisor watchdog: step mod 40, count seen, setpoint age [ticks], "
                              "state (0 flying, 1 level out, 2 motors off)",
                       "imu": "IMU noise state (written by the FMU)"}


def _output_variables() -> tuple[Variable, ...]:
    vec = lambda n, unit, d: tuple(Variable(f"{n}.{c}", unit, 0.0, f"{d} ({c})") for c in _VEC)  # noqa: E731
    return (*vec("pos", "m", "position, world frame ENU"), *vec("vel", "m/s", "velocity, world frame ENU"),
            *(Variable(f"q.{c}", "1", 1.0 if c == "w" else 0.0, f"attitude quaternion body to world ({c})")
              for c in "wxyz"),
            *vec("omega", "rad/s", "body angular rate"),
            *(Variable(f"thrust.{k}", "N", 0.0, f"thrust of motor {k} (1 front-right, 2 rear-right, "
                       "3 rear-left, 4 front-left)") for k in range(1, 5)),
            *imu_output_variables(),
            *(Variable(f"pwm.{k}", "1", 0.0, f"PWM command of motor {k}, 0..65535") for k in range(1, 5)),
            *(Variable(v.name.replace("imu.", "imu_mean.", 1), v.unit, v.start,
                       f"{v.description}; the firmware's readings averaged over its 10 ms prediction "
                       "window (what its EKF predicts with)") for v in imu_output_variables()))


def _input_variables() -> tuple[Variable, ...]:
    acc = tuple(Variable(f"a_cmd.{c}", "m/s2", 0.0, f"NI command: desired acceleration, world ENU ({c}); "
                         "the base station's half of the chain turns it into a cflib setpoint") for c in _VEC)
    wind = tuple(Variable(f"wind.{c}", "m/s", 0.0, f"air velocity at the vehicle, world ENU ({c})")
                 for c in _VEC)
    return (*acc, Variable("yaw_cmd", "rad", 0.0, "commanded heading about world +Z (sent as a yaw rate)"),
            *wind, Variable("motors_off", "1", 0.0, "0: motors run; 1: PWM 0 (an agent failure)"),
            *(Variable(n, _EST[n.split(".")[1]][0], 1.0 if n == "est.q.w" else 0.0,
                       f"{_EST[n.split('.')[1]][1]} ({n.split('.')[2]}), used when state_estimate = 1")
              for n in CRAZYFLIE_INPUT_NAMES[8:18]),
            Variable("setpoint_count", "1", -1.0, "setpoints received so far (the command link writes "
                     "it; the supervisor's watchdog times the silence since it last changed); < 0: "
                     "a setpoint at every communication point, no watchdog"))


_EST = {"pos": ("m", "estimated position, world"), "vel": ("m/s", "estimated velocity, world"),
        "q": ("1", "estimated attitude quaternion body to world")}


def crazyflie_model(params: CrazyflieParams | None = None) -> ContinuousModel:
    """The ``crazyflie`` plant (module docstring): the stock firmware's ``controller_pid``
    flying a Crazyflie 2.1, fed by the base station's half of the command chain.

    ``params`` gives the FMU parameters' start values (default :class:`CrazyflieParams`:
    legacy propellers, the attitude interface).  The FMU's integration step must be
    :data:`TICK` (1 ms, the firmware's loop); communication steps whole multiples of it.
    """
    params = CrazyflieParams() if params is None else params
    parameters = tuple(Variable(name, unit, value, desc) for (name, _, _, unit, desc), value
                       in zip(crazyflie_parameter_table(), params.values()))
    ode, output, init, project, update = _functions(len(parameters))
    x0 = [v + 0.0 for v in ca.DM(init(params.values())).full().ravel().tolist()]  # no -0.0 starts
    states = (*_state_variables(x0[:_NOISE0]), *imu_state_variables())
    noise = NoiseStates(first=_NOISE0, count=6, counter=_NX - 1,
                        seed_parameter=CRAZYFLIE_PARAMETER_NAMES.index("imu_seed"))
    return ContinuousModel(
        name="crazyflie",
        description="Crazyflie 2.1 flying the stock firmware's controller_pid (attitude/rate PIDs "
                    "500 Hz, velocity PIDs 100 Hz, legacy mixer, battery-compensated thrust map), "
                    "rotor-speed dynamics, fed by the base station's cflib setpoint from a_cmd",
        states=states, inputs=_input_variables(), outputs=_output_variables(), parameters=parameters,
        ode=ode, output=output, init=init, project=project, update=update,
        extra={"tick": f"{TICK}", "firmware": "bitcraze/crazyflie-firmware 2a18fc29 (controller_pid)"},
        noise=noise)
