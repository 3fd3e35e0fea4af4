"""The quadcopter plant with its inner loop, as a :class:`ContinuousModel`.

Rigid body (the paper's eq. 8, ENU, +Z up)::

    p' = v
    m v' = -m g e_z + R(q) (0, 0, sum T_i) - m R D R^T (v - wind)   (D = diag(drag_xy, drag_xy, drag_z))
    q' = ½ q ⊗ (0, ω)                     (unit quaternion (w, x, y, z), body → world)
    I ω' = -ω × I ω + tau(T)              (X-frame mixer, see allocation_matrix)
    T_i' = (T_cmd,i - T_i) / motor_tau    (first-order motor lag, T_cmd in range)

(I: the full inertia tensor, products of inertia included.)

with ``T_cmd = inner_loop_thrusts(a_cmd, yaw_cmd, R, ω)`` (see :mod:`._inner_loop`).
The inner loop runs inside the model, in continuous time, so one FMU is the quadcopter
plus its inner loop and behaves as ``p'' ≈ a_cmd`` within the inner-loop bandwidth.

State (17 + 7): pos (3), vel (3), q (4), omega (3), motor thrusts (4), then the IMU's
noise samples (6) and their step counter, written by the FMU after every step
(:mod:`._imu`).  Inputs: a_cmd.x/y/z [m/s2], yaw_cmd [rad], wind.x/y/z [m/s] (air
velocity at the vehicle, ENU; 0 = still air; acts only through the rotor drag),
motors_off (0: running; 1: every thrust command is 0 and the motors spin down with
``motor_tau``: an agent failure).
Outputs: pos, vel, q (normalised), omega, thrust.1..4 (states, no direct feedthrough),
then imu.acc.x/y/z [m/s2] and imu.gyro.x/y/z [rad/s] (body frame; the accelerometer
depends on the wind input through the drag).  Parameters: :data:`PARAMETER_NAMES`.
"""

from __future__ import annotations

import casadi as ca

from ._imu import IMU_NOISE_STATE_NAMES, IMU_OUTPUT_NAMES, imu_output_variables, imu_outputs, imu_state_variables
from ._inner_loop import QuadSymbols, allocation_matrix, angular_acceleration, inner_loop_thrusts
from ._quad_params import PARAMETER_NAMES, QuadcopterParams, parameter_table
from ._rotations import quat_derivative, quat_from_yaw, quat_normalise, quat_to_rotmat
from ._spec import ContinuousModel, NoiseStates, Variable

__all__ = [
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "RISE_TIME_90",
    "RISE_TIME_90_YAW",
    "RISE_TIME_90_Z",
    "BANDWIDTH_XY",
    "BANDWIDTH_Z",
    "quadcopter_model",
]

# Design figures of the default inner loop (docs/quadcopter.md), from its linearisation
# about hover; ``inner_loop_figures(QuadcopterParams())`` recomputes them (the constants
# are those values rounded up, so "reaches 90 % within RISE_TIME_90" is a sharp test).
# Horizontal: a/a_cmd = p^3/(s+p)^3, p = ATTITUDE_POLE = 35 rad/s (cascade attitude P ->
# rate PD, triple pole); an Erlang-3 step reaches 90 % at 5.3223/p = 0.15207 s; the -3 dB
# bandwidth is p*sqrt(2^(1/3)-1) = 17.84 rad/s.
RISE_TIME_90 = 0.153  # s, horizontal acceleration
BANDWIDTH_XY = 17.84  # rad/s, horizontal acceleration
# Vertical: a_z/a_cmd_z = 1/(motor_tau s + 1): 90 % at ln(10) motor_tau = 0.16579 s (the
# slowest translational axis with motor_tau = 0.072 s).
RISE_TIME_90_Z = 0.166  # s
BANDWIDTH_Z = 13.89  # rad/s
# Yaw angle: triple pole at YAW_POLE = 10 rad/s, 90 % at 0.5322 s (small steps; the
# sin-shaped attitude error makes larger steps slower), bandwidth 5.10 rad/s.
RISE_TIME_90_YAW = 0.536  # s

_VEC = ("x", "y", "z")

INPUT_NAMES = ("a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd", "wind.x", "wind.y", "wind.z",
               "motors_off")
_STATE_OUTPUT_NAMES = (*(f"pos.{c}" for c in _VEC), *(f"vel.{c}" for c in _VEC),
                       "q.w", "q.x", "q.y", "q.z", *(f"omega.{c}" for c in _VEC),
                       "thrust.1", "thrust.2", "thrust.3", "thrust.4")
OUTPUT_NAMES = (*_STATE_OUTPUT_NAMES, *IMU_OUTPUT_NAMES)
_NX_BODY = len(_STATE_OUTPUT_NAMES)  # the rigid body and motors; the IMU noise states follow
_NX = _NX_BODY + len(IMU_NOISE_STATE_NAMES)
_NOISE = NoiseStates(first=_NX_BODY, count=6, counter=_NX - 1,
                     seed_parameter=PARAMETER_NAMES.index("imu_seed"))


_OUTPUT_DESCRIPTIONS = (
    *(f"position, world frame ENU ({c})" for c in _VEC),
    *(f"velocity, world frame ENU ({c})" for c in _VEC),
    *(f"attitude quaternion body to world ({c})" for c in "wxyz"),
    *(f"body angular rate ({c})" for c in _VEC),
    *(f"thrust of motor {k} (1 front-right, 2 rear-right, 3 rear-left, 4 front-left)"
      for k in range(1, 5)),
)


def _state_variables(x0: list[float]) -> tuple[Variable, ...]:
    units = ("m",) * 3 + ("m/s",) * 3 + ("1",) * 4 + ("rad/s",) * 3 + ("N",) * 4
    return tuple(Variable(n, u, float(s), d) for n, u, s, d in
                 zip(_STATE_OUTPUT_NAMES, units, x0, _OUTPUT_DESCRIPTIONS))


def _input_variables() -> tuple[Variable, ...]:
    acc = tuple(Variable(f"a_cmd.{c}", "m/s2", 0.0,
                         f"commanded acceleration, world frame ENU ({c})") for c in _VEC)
    wind = tuple(Variable(f"wind.{c}", "m/s", 0.0,
                          f"air velocity at the vehicle, world frame ENU ({c})") for c in _VEC)
    off = Variable("motors_off", "1", 0.0, "0: motors run; 1: every motor's thrust command is 0 "
                   "(an agent failure: it falls)")
    return (*acc, Variable("yaw_cmd", "rad", 0.0, "commanded heading about world +Z"), *wind, off)


def _parameter_variables(params: QuadcopterParams) -> tuple[Variable, ...]:
    return tuple(Variable(info.name, info.unit, value, info.description)
                 for info, value in zip(parameter_table(), params.values()))


def _rhs(x: ca.SX, u: ca.SX, s: QuadSymbols) -> ca.SX:
    """x' (17,) of the rigid body, motors and inner loop (module docstring)."""
    vel, q, omega, thrust = x[3:6], x[6:10], x[10:13], x[13:17]
    rot = quat_to_rotmat(quat_normalise(q))
    wrench = allocation_matrix(s) @ thrust
    airspeed_body = rot.T @ (vel - u[4:7])
    drag = rot @ (s.drag * airspeed_body)
    acc = rot[:, 2] * wrench[0] / s.mass - ca.vertcat(0.0, 0.0, s.gravity) - drag
    omega_dot = angular_acceleration(wrench[1:4], omega, s)
    thrust_cmd = (1.0 - u[7]) * inner_loop_thrusts(u[0:3], u[3], rot, omega, thrust, s)  # motors_off
    thrust_dot = (thrust_cmd - thrust) / s.motor_tau
    return ca.vertcat(vel, acc, quat_derivative(q, omega), omega_dot, thrust_dot)


def _imu(x: ca.SX, u: ca.SX, p: ca.SX, s: QuadSymbols) -> ca.SX:
    """(6,) the IMU outputs: the specific force R^T (a - g_vec) from the model's own p''."""
    rot = quat_to_rotmat(quat_normalise(x[6:10]))
    acc = _rhs(x[0:_NX_BODY], u, s)[3:6]
    force = rot.T @ (acc + ca.vertcat(0.0, 0.0, s.gravity))
    return imu_outputs(specific_force_body=force, omega=x[10:13], noise=x[_NX_BODY:_NX_BODY + 6], p=p)


def _functions(nx: int, nu: int, np_: int) -> tuple[ca.Function, ...]:
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", np_)
    s = QuadSymbols.of(p)
    xdot = ca.vertcat(_rhs(x[0:_NX_BODY], u, s), ca.SX.zeros(nx - _NX_BODY))
    ode = ca.Function("quadcopter_ode", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])
    y = ca.vertcat(x[0:6], quat_normalise(x[6:10]), x[10:17], _imu(x, u, p, s))
    output = ca.Function("quadcopter_output", [x, u, p], [y], ["x", "u", "p"], ["y"])
    hover = s.mass * s.gravity / 4.0
    x0 = ca.vertcat(s.init_pos, s.init_vel, quat_from_yaw(s.init_yaw), ca.SX.zeros(3),
                    hover, hover, hover, hover, ca.SX.zeros(nx - _NX_BODY))
    init = ca.Function("quadcopter_init", [p], [x0], ["p"], ["x0"])
    xp = ca.vertcat(x[0:6], quat_normalise(x[6:10]), x[10:nx])
    project = ca.Function("quadcopter_project", [x], [xp], ["x"], ["x_projected"])
    return ode, output, init, project


def quadcopter_model(params: QuadcopterParams | None = None) -> ContinuousModel:
    """Crazyflie-like quadcopter with its inner loop (``p'' ≈ a_cmd``).

    ``params`` gives the start values of the FMU parameters (default: Crazyflie 2.1,
    :class:`QuadcopterParams`).  The inner loop is the firmware's cascade (attitude P ->
    body-rate PD with angular-acceleration feedback) on a geometric SO(3) error with a
    differential-flatness thrust mapping, tilt and thrust limits (``docs/quadcopter.md``);
    with the defaults its horizontal acceleration response is ``p^3/(s+p)^3``, p = 35 rad/s:
    bandwidth :data:`BANDWIDTH_XY` = 17.8 rad/s, 90 % rise time :data:`RISE_TIME_90` = 0.153 s;
    vertical :data:`RISE_TIME_90_Z`.
    """
    params = QuadcopterParams() if params is None else params
    inputs = _input_variables()
    parameters = _parameter_variables(params)
    ode, output, init, project = _functions(_NX, len(inputs), len(parameters))
    x0 = ca.DM(init(params.values())).full().ravel().tolist()
    states = (*_state_variables(x0[:_NX_BODY]), *imu_state_variables())
    # the first 17 outputs are states (normalised q equals the unit start q); then the IMU
    outputs = (*states[:_NX_BODY], *imu_output_variables())
    return ContinuousModel(
        name="quadcopter",
        description="Crazyflie 2.1 quadcopter (Newton-Euler, quaternion attitude, motor "
                    "lag, rotor drag) with a cascade attitude/rate inner loop: p'' ~ a_cmd",
        states=states, inputs=inputs, outputs=outputs, parameters=parameters,
        ode=ode, output=output, init=init, project=project,
        extra={"rise_time_90": f"{RISE_TIME_90}", "bandwidth_xy": f"{BANDWIDTH_XY}"},
        noise=_NOISE,
    )
