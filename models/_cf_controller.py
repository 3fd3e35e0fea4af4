"""One tick of the stock firmware's ``controller_pid`` and power distribution, on CasADi.

Our implementation of ``controllerPid`` (controller_pid.c), ``positionController`` /
``velocityController`` (position_controller_pid.c), the attitude and rate PIDs
(attitude_pid_controller.c) and ``powerDistributionLegacy`` (power_distribution_quadrotor.c)
of bitcraze/crazyflie-firmware 2a18fc299d7b48cf094d26c38a79f33dec64b5d7 (read, not copied;
GPL-3.0).  The stabilizer loop calls it at 1 kHz (``stabilizerStep``); the position/velocity
controller runs on steps divisible by 10 (100 Hz), the attitude and rate PIDs on even steps
(500 Hz), the mixer on every step.

The two setpoint kinds of :class:`~._cf_params.SetpointInterface` fix the setpoint's modes:

* attitude (cflib ``send_setpoint``, crtp_commander_rpyt.c): x, y, z disabled, roll and pitch
  absolute, yaw as a rate; the thrust and the roll/pitch angles are the setpoint's;
* velocity (cflib ``send_velocity_world_setpoint``, crtp_commander_generic.c): x, y, z
  velocity, yaw as a rate; thrust and roll/pitch from the velocity PIDs.

Position setpoints (the position PIDs) are not among them, so their PIDs are not modelled.

Memory (:data:`CONTROLLER_MEMORY_NAMES`): each PID's integral and previous measurement (the
velocity PIDs also their D filter), the desired attitude, the thrust and the int16 outputs
held between the ticks that write them.  Units are the firmware's: degrees, deg/s, m, m/s
and the 0..65535 thrust scale.  Angles follow the firmware's state convention (roll, yaw as
ZYX Euler angles, pitch with the opposite sign: positive nose up).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ._cf_firmware import (
    UINT16_MAX,
    PidGains,
    cap_angle,
    legacy_mixer,
    lpf2p_coefficients,
    pid_update,
    saturate_int16,
)

__all__ = ["CONTROLLER_MEMORY_NAMES", "ControllerSymbols", "controller_reset", "controller_tick",
           "SETPOINT_NAMES", "STATE_NAMES"]

ATTITUDE_RATE = 500.0  # Hz, stabilizer_types.h ATTITUDE_RATE
POSITION_RATE = 100.0  # Hz, POSITION_RATE
MAIN_LOOP_RATE = 1000.0  # Hz, RATE_MAIN_LOOP
_RP_OVERHEAD = 1.10  # position_controller_pid.c rpLimitOverhead
_THRUST_SCALE = 1000.0  # thrustScale
_VZ_OUTPUT_LIMIT = 32767.0 / _THRUST_SCALE  # UINT16_MAX / 2 (integer division) / thrustScale

_ATT_LOOPS = ("roll", "pitch", "yaw", "roll_rate", "pitch_rate", "yaw_rate")
_VEL_LOOPS = ("vx", "vy", "vz")
CONTROLLER_MEMORY_NAMES: tuple[str, ...] = (
    *(f"fw.pid.{loop}.{v}" for loop in _ATT_LOOPS for v in ("integ", "prev")),
    *(f"fw.pid.{loop}.{v}" for loop in _VEL_LOOPS for v in ("integ", "prev", "lpf1", "lpf2")),
    "fw.desired.roll", "fw.desired.pitch", "fw.desired.yaw", "fw.actuator_thrust",
    "fw.control.roll", "fw.control.pitch", "fw.control.yaw",
)
# The setpoint in firmware units: attitude.roll, attitude.pitch [deg], attitudeRate.yaw
# [deg/s], thrust [0..65535], velocity.x/y/z [m/s] (world).
SETPOINT_NAMES = ("roll", "pitch", "yawrate", "thrust", "vx", "vy", "vz")
# The estimator's state_t in firmware units: attitude roll, pitch, yaw [deg], position [m],
# velocity [m/s] (world).
STATE_NAMES = ("roll", "pitch", "yaw", "x", "y", "z", "vx", "vy", "vz")
_IDX = {n: i for i, n in enumerate(CONTROLLER_MEMORY_NAMES)}


@dataclass(frozen=True, slots=True)
class ControllerSymbols:
    """The controller's constants (CasADi scalars): the PIDs and the velocity limits;
    ``velocity_interface`` is 1 for velocity setpoints, 0 for attitude setpoints;
    ``quantise`` False replaces the float → integer truncations by identities (a
    linearisation's model of them)."""

    pids: dict[str, PidGains]
    thrust_base: ca.SX
    thrust_min: ca.SX
    r_limit: ca.SX
    p_limit: ca.SX
    velocity_interface: ca.SX
    quantise: bool = True

    @staticmethod
    def of(par: dict[str, ca.SX], *, quantise: bool = True) -> ControllerSymbols:
        """From the plant's parameters by name (:mod:`._cf_params` field names)."""
        dt_att = 1.0 / ATTITUDE_RATE
        dt_pos = 1.0 / POSITION_RATE
        pids = {loop: PidGains(par[f"{loop}_kp"], par[f"{loop}_ki"], par[f"{loop}_kd"], 0.0,
                               dt_att, par[f"{loop}_ilimit"], 0.0) for loop in _ATT_LOOPS}
        d_filter = lpf2p_coefficients(POSITION_RATE, par["velocity_lpf_cutoff"])
        limits = {"vx": par["p_limit"] * _RP_OVERHEAD, "vy": par["r_limit"] * _RP_OVERHEAD,
                  "vz": _VZ_OUTPUT_LIMIT}
        for loop in _VEL_LOOPS:
            pids[loop] = PidGains(par[f"{loop}_kp"], par[f"{loop}_ki"], par[f"{loop}_kd"], 0.0,
                                  dt_pos, par["velocity_ilimit"], limits[loop], d_filter)
        return ControllerSymbols(pids=pids, thrust_base=par["thrust_base"],
                                 thrust_min=par["thrust_min_cmd"], r_limit=par["r_limit"],
                                 p_limit=par["p_limit"],
                                 velocity_interface=par["setpoint_interface"], quantise=quantise)


def _slot(mem: ca.SX, loop: str, n: int) -> ca.SX:
    k = _IDX[f"fw.pid.{loop}.integ"]
    return mem[k:k + n]


def _velocity_controller(mem: dict[str, ca.SX], sp: ca.SX, st: ca.SX,
                         c: ControllerSymbols) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``positionController`` without position modes, then ``velocityController``:
    ``(thrust, roll, pitch)`` and the velocity PIDs' new memory in ``mem``."""
    yaw = st[2] * ca.pi / 180.0
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    sp_vx = sp[4] * cy + sp[5] * sy  # world → body-yaw frame (setpoint->velocity_body false)
    sp_vy = sp[5] * cy - sp[4] * sy
    body_vx = st[6] * cy + st[7] * sy
    body_vy = -st[6] * sy + st[7] * cy
    out_x, mem["vx"] = pid_update(c.pids["vx"], mem["vx"], sp_vx, body_vx)
    out_y, mem["vy"] = pid_update(c.pids["vy"], mem["vy"], sp_vy, body_vy)
    pitch = -out_x
    roll = -out_y
    roll = ca.fmin(ca.fmax(roll, -c.r_limit), c.r_limit)
    pitch = ca.fmin(ca.fmax(pitch, -c.p_limit), c.p_limit)
    raw, mem["vz"] = pid_update(c.pids["vz"], mem["vz"], sp[6], st[8])
    thrust = raw * _THRUST_SCALE + c.thrust_base
    thrust = ca.if_else(thrust < c.thrust_min, c.thrust_min, thrust)
    thrust = ca.fmin(ca.fmax(thrust, 0.0), UINT16_MAX)
    return thrust, roll, pitch


def controller_reset(state: ca.SX) -> ca.SX:
    """The memory after ``controllerPidReinitialize`` (the first tick and a zero thrust
    reset it): integrals 0, previous measurements the state's attitude (0 for rates and
    velocities), D filters cleared, desired attitude the state's, thrust and outputs 0."""
    mem = ca.SX.zeros(len(CONTROLLER_MEMORY_NAMES)) if isinstance(state, ca.SX) else \
        ca.MX.zeros(len(CONTROLLER_MEMORY_NAMES))
    for k, loop in enumerate(("roll", "pitch", "yaw")):
        mem[_IDX[f"fw.pid.{loop}.prev"]] = state[k]
        mem[_IDX[f"fw.desired.{loop}"]] = state[k]
    return mem


def _plus_zero(v: ca.SX) -> ca.SX:
    """``0 + v`` as an SX select of ``v`` gives it (``(c ? v : 0) + (!c ? v : 0)``: −0.0
    becomes +0.0, every other value kept), an if_else with ``v`` on both sides (CasADi
    would fold ``v + 0``)."""
    return ca.if_else(v > 0, v, v)


def _at(known: bool | None, tick: ca.SX, new: ca.SX, held: ca.SX, also: ca.SX | None = None) -> ca.SX:
    """``if_else(tick and also, new, held)`` where ``tick`` is a loop's rate condition;
    ``known``: whether this tick is one of the loop's (None: ``tick`` decides at run time),
    then the value that select gives without the side it does not take (``new`` is not
    computed when False): bit for bit the run-time select's."""
    if known is None:
        return ca.if_else(tick if also is None else ca.logic_and(tick, also), new, held)
    if not known:
        return _plus_zero(held)
    return _plus_zero(new) if also is None else ca.if_else(also, new, held)


def controller_tick(memory: ca.SX, step: ca.SX, setpoint: ca.SX, state: ca.SX, gyro: ca.SX,
                    c: ControllerSymbols, level: ca.SX | None = None,
                    rates: tuple[bool | None, bool | None] = (None, None)) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """One ``controllerPid`` call and ``powerDistributionLegacy``: ``(new memory, control
    (4,) = (thrust, roll, pitch, yaw), motor commands (4,), PID outputs (6,))``, the last the
    attitude PIDs' rate setpoints [deg/s] and the rate PIDs' outputs before the int16
    saturation (roll, pitch, yaw each; the values of an attitude tick).

    Args:
        memory: (:data:`CONTROLLER_MEMORY_NAMES`,) the controller's memory.
        step: the stabilizer step (an integer; the loops run when it is divisible by 2, 10).
        setpoint: (:data:`SETPOINT_NAMES`,) firmware units.
        state: (:data:`STATE_NAMES`,) firmware units.
        gyro: (3,) ``sensorData.gyro`` [deg/s] (body x forward, y left, z up; filtered).
        c: the constants.
        level: 1 where the supervisor levels the vehicle (:mod:`._cf_supervisor`: x and y
            disabled, so roll and pitch are the setpoint's at the attitude ticks on either
            interface); None: never.
        rates: whether this tick runs the 500 Hz (attitude) and the 100 Hz (velocity) loops,
            each None (``step`` decides at run time, both sides evaluated and selected, as
            CasADi's SX ``if_else`` does) or known (the loop's side not taken is not built;
            the same bits: the FMU's tick dispatches on ``step`` to these variants).
    """
    att, pos = rates
    att_tick = ca.fmod(step, MAIN_LOOP_RATE / ATTITUDE_RATE) == 0 if att is None else None
    pos_tick = ca.fmod(step, MAIN_LOOP_RATE / POSITION_RATE) == 0 if pos is None else None
    mem = {loop: _slot(memory, loop, 2) for loop in _ATT_LOOPS}
    mem |= {loop: _slot(memory, loop, 4) for loop in _VEL_LOOPS}
    des_roll, des_pitch, des_yaw = (memory[_IDX[f"fw.desired.{a}"]] for a in ("roll", "pitch", "yaw"))
    thrust = memory[_IDX["fw.actuator_thrust"]]
    out = [memory[_IDX[f"fw.control.{a}"]] for a in ("roll", "pitch", "yaw")]
    # yaw in velocity mode: the desired yaw integrates the yaw rate (yawMaxDelta = 0)
    yaw_next = cap_angle(cap_angle(des_yaw + setpoint[2] / ATTITUDE_RATE)) if att is not False else None
    des_yaw = _at(att, att_tick, yaw_next, des_yaw)
    # 100 Hz: position/velocity controller (its outputs overwritten below in attitude mode)
    old = dict(mem)
    v_thrust = v_roll = v_pitch = None
    if pos is not False:
        v_thrust, v_roll, v_pitch = _velocity_controller(mem, setpoint, state, c)
    for loop in _VEL_LOOPS:
        mem[loop] = _at(pos, pos_tick, mem[loop], old[loop])
    thrust = _at(pos, pos_tick, v_thrust, thrust)
    des_roll = _at(pos, pos_tick, v_roll, des_roll)
    des_pitch = _at(pos, pos_tick, v_pitch, des_pitch)
    # 500 Hz: manual thrust / angles (attitude mode), attitude PID, rate PID
    manual = c.velocity_interface == 0
    thrust = _at(att, att_tick, setpoint[3], thrust, manual)
    angles = manual if level is None else ca.logic_or(manual, level)
    des_roll = _at(att, att_tick, setpoint[0], des_roll, angles)
    des_pitch = _at(att, att_tick, setpoint[1], des_pitch, angles)
    rate_r, m_r = pid_update(c.pids["roll"], mem["roll"], des_roll, state[0])
    rate_p, m_p = pid_update(c.pids["pitch"], mem["pitch"], des_pitch, state[1])
    rate_y, m_y = pid_update(c.pids["yaw"], mem["yaw"], des_yaw, state[2], yaw_angle=True)
    o_r, n_rr = pid_update(c.pids["roll_rate"], mem["roll_rate"], rate_r, gyro[0])
    o_p, n_pr = pid_update(c.pids["pitch_rate"], mem["pitch_rate"], rate_p, -gyro[1])
    o_y, n_yr = pid_update(c.pids["yaw_rate"], mem["yaw_rate"], rate_y, gyro[2])
    new_att = {"roll": m_r, "pitch": m_p, "yaw": m_y, "roll_rate": n_rr, "pitch_rate": n_pr,
               "yaw_rate": n_yr}
    for loop in _ATT_LOOPS:
        mem[loop] = _at(att, att_tick, new_att[loop], mem[loop])
    q = c.quantise
    ctrl = (saturate_int16(o_r, quantise=q), saturate_int16(o_p, quantise=q), -saturate_int16(o_y, quantise=q))
    out = [_at(att, att_tick, new, held) for new, held in zip(ctrl, out)]
    new_memory = ca.vertcat(*(mem[loop] for loop in (*_ATT_LOOPS, *_VEL_LOOPS)),
                            des_roll, des_pitch, des_yaw, thrust, *out)
    # zero thrust: outputs 0 and the controller reinitialised (desired yaw: the state's)
    off = thrust == 0
    new_memory = ca.if_else(off, controller_reset(state), new_memory)
    control = ca.if_else(off, ca.SX.zeros(4) if isinstance(thrust, ca.SX) else ca.MX.zeros(4),
                         ca.vertcat(thrust, *out))
    motors = legacy_mixer(control[0], control[1], control[2], control[3], quantise=q)
    return new_memory, control, motors, ca.vertcat(rate_r, rate_p, rate_y, o_r, o_p, o_y)
