"""The stock Crazyflie firmware's numerical building blocks, on CasADi symbols.

Our own implementation, written from reading bitcraze/crazyflie-firmware at commit
2a18fc299d7b48cf094d26c38a79f33dec64b5d7 (GPL-3.0; no code of it is copied here).  Each
function names the firmware file and function it reproduces; ``docs/quadcopter.md`` ("The
``crazyflie`` plant: the stock firmware") lists every constant with its source.

The firmware computes in single precision and these functions in double: results agree to
float32 round-off, except where a float → integer conversion (which truncates toward zero)
lands on the other side of an integer (``benchmarks/firmware_lockstep.py`` measures both).

Every function accepts ``casadi.SX``/``MX`` (or ``DM``) arguments and returns the same kind,
so it builds the plant's FMU and evaluates numbers for tests alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

__all__ = [
    "INT16_LIMIT",
    "UINT16_MAX",
    "PidGains",
    "battery_compensation",
    "cap_angle",
    "legacy_mixer",
    "lpf2p_apply",
    "lpf2p_coefficients",
    "lpf2p_steady_state",
    "motor_thrust_from_voltage",
    "pid_update",
    "power_cap",
    "pwm_duty",
    "saturate_int16",
    "trunc",
]

UINT16_MAX = 65535.0
INT16_LIMIT = 32767.0  # attitude_pid_controller.c saturateSignedInt16: ±INT16_MAX

Sym = ca.SX | ca.MX | ca.DM


def trunc(x: Sym, *, quantise: bool = True) -> Sym:
    """C's float → integer conversion: toward zero (``quantise`` False: ``x`` itself, the
    quantiser's unit-gain linear model, e.g. for a linearisation)."""
    return ca.if_else(x >= 0, ca.floor(x), ca.ceil(x)) if quantise else x


def saturate_int16(x: Sym, *, quantise: bool = True) -> Sym:
    """``saturateSignedInt16`` (attitude_pid_controller.c): clamp to ±32767, then truncate."""
    return ca.if_else(x > INT16_LIMIT, INT16_LIMIT,
                      ca.if_else(x < -INT16_LIMIT, -INT16_LIMIT, trunc(x, quantise=quantise)))


def _clamp(x: Sym, lo: Sym, hi: Sym) -> Sym:
    """``constrain`` (num.c): ``lo`` below, ``hi`` above, else ``x``."""
    return ca.if_else(x < lo, lo, ca.if_else(x > hi, hi, x))


def _wrap_once(x: Sym) -> Sym:
    """One ±360 wrap into [-180, 180] (pid.c's yaw error and delta: one correction)."""
    return ca.if_else(x > 180.0, x - 360.0, ca.if_else(x < -180.0, x + 360.0, x))


def cap_angle(x: Sym) -> Sym:
    """``capAngle`` (controller_pid.c) for angles within one turn of [-180, 180] [deg]."""
    return _wrap_once(x)


# ------------------------------------------------------------------------ filter.c

def lpf2p_coefficients(sample_hz: Sym, cutoff_hz: Sym) -> tuple[Sym, Sym, Sym, Sym, Sym]:
    """``(b0, b1, b2, a1, a2)`` of ``lpf2pSetCutoffFreq`` (filter.c): a 2-pole Butterworth
    low-pass by the bilinear transform with prewarping, ``ohm = tan(pi fc / fs)``."""
    ohm = ca.tan(math.pi * cutoff_hz / sample_hz)
    k = 2.0 * math.cos(math.pi / 4.0)
    c = 1.0 + k * ohm + ohm * ohm
    b0 = ohm * ohm / c
    return b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - k * ohm + ohm * ohm) / c


def lpf2p_apply(coefficients: tuple[Sym, Sym, Sym, Sym, Sym], delay: Sym,
                sample: Sym) -> tuple[Sym, Sym]:
    """``lpf2pApply`` (filter.c), direct form II: ``(output, new delay (2,))`` for the
    delay elements ``delay = (d1, d2)``."""
    b0, b1, b2, a1, a2 = coefficients
    d0 = sample - delay[0] * a1 - delay[1] * a2
    out = d0 * b0 + delay[0] * b1 + delay[1] * b2
    return out, ca.vertcat(d0, delay[0])


def lpf2p_steady_state(coefficients: tuple[Sym, Sym, Sym, Sym, Sym], value: Sym) -> Sym:
    """The delay elements (2,) at which a constant input ``value`` passes unchanged
    (``d = value / (1 + a1 + a2)``; the filter's DC gain is 1)."""
    _, _, _, a1, a2 = coefficients
    d = value / (1.0 + a1 + a2)
    return ca.vertcat(d, d)


# --------------------------------------------------------------------------- pid.c

@dataclass(frozen=True, slots=True)
class PidGains:
    """One ``PidObject``'s constants (pid.h): gains, ``dt`` [s], integral limit ``i_limit``
    (0: none), output limit ``output_limit`` (0: none) and the D filter (``pidInit``'s
    ``enableDFilter``: ``d_filter`` the lpf2p coefficients, or None)."""

    kp: Sym
    ki: Sym
    kd: Sym
    kff: Sym
    dt: Sym
    i_limit: Sym
    output_limit: Sym
    d_filter: tuple[Sym, Sym, Sym, Sym, Sym] | None = None

    @property
    def state_size(self) -> int:
        """Memory of the PID: integral and previous measurement, and the D filter's delay."""
        return 4 if self.d_filter is not None else 2


def _limit(x: Sym, limit: Sym) -> Sym:
    """Clamp to ±limit unless ``limit`` is 0 (pid.c's convention)."""
    return ca.if_else(limit != 0, _clamp(x, -limit, limit), x)


def pid_update(g: PidGains, memory: Sym, desired: Sym, measured: Sym, *,
               yaw_angle: bool = False) -> tuple[Sym, Sym]:
    """``pidUpdate`` (pid.c, the default build without CONTROLLER_PID_FILTER_ALL):
    ``(output, new memory)``.

    ``memory`` = (integral, previous measurement[, D-filter delay (2)]).  P on the error,
    D on the measurement (``-(measured - previous) / dt``, through the lpf2p filter when
    enabled), I the error integrated with ``dt`` and clamped to ±i_limit, feed-forward
    ``kff * desired``; the sum clamped to ±output_limit.  ``yaw_angle``: error and delta
    wrapped once into [-180, 180] deg.
    """
    integ, prev = memory[0], memory[1]
    error = desired - measured
    delta = -(measured - prev)
    if yaw_angle:
        error, delta = _wrap_once(error), _wrap_once(delta)
    output = g.kp * error
    if g.d_filter is not None:
        deriv, delay = lpf2p_apply(g.d_filter, memory[2:4], delta / g.dt)
    else:
        deriv, delay = delta / g.dt, None
    output = output + g.kd * deriv
    integ = _limit(integ + error * g.dt, g.i_limit)
    output = output + g.ki * integ
    output = output + g.kff * desired
    output = _limit(output, g.output_limit)
    new = [integ, measured] + ([delay] if delay is not None else [])
    return output, ca.vertcat(*new)


# ----------------------------------------- power_distribution_quadrotor.c, motors.c

def legacy_mixer(thrust: Sym, roll: Sym, pitch: Sym, yaw: Sym, *, quantise: bool = True) -> Sym:
    """``powerDistributionLegacy``: the four motor commands (4,) (M1 front-right, M2
    rear-right, M3 rear-left, M4 front-left) as the integers the firmware stores.

    ``roll``, ``pitch``, ``yaw`` are the controller's int16 outputs; ``r = roll / 2`` and
    ``p = pitch / 2`` truncated to int16, each motor ``thrust ∓ r ± p ± yaw`` truncated to
    int32 (``quantise`` False: without the truncations).
    """
    def t(x: Sym) -> Sym:
        return trunc(x, quantise=quantise)

    r, p = t(roll / 2.0), t(pitch / 2.0)
    return ca.vertcat(t(thrust - r + p + yaw), t(thrust - r - p - yaw), t(thrust + r - p + yaw),
                      t(thrust + r + p - yaw))


def motor_thrust_from_voltage(coefficients: Sym, voltage: Sym) -> Sym:
    """The cubic motor-voltage → thrust fit (platform_defaults_cf2.h ``VMOTOR2THRUST0..3``)
    [N] at motor voltage ``voltage`` [V]."""
    c0, c1, c2, c3 = coefficients[0], coefficients[1], coefficients[2], coefficients[3]
    return c0 + voltage * (c1 + voltage * (c2 + voltage * c3))


def _cbrt(x: Sym) -> Sym:
    return ca.sign(x) * ca.fabs(x) ** (1.0 / 3.0)


def battery_compensation(command: Sym, supply_voltage: Sym, coefficients: Sym,
                         thrust_max: Sym, thrust_min: Sym, *, quantise: bool = True) -> Sym:
    """``motorsCompensateBatteryVoltage`` (motors.c, CONFIG_ENABLE_THRUST_BAT_COMPENSATED):
    the PWM ratio (0..65535 scale, truncated to int32 as ``batteryCompensation`` in
    stabilizer.c stores it) that makes one motor produce ``command / 65535 * thrust_max`` [N]
    at ``supply_voltage`` [V]: the motor voltage from the inverse of the cubic fit (Cardano);
    0 below ``thrust_min``."""
    c0, c1, c2, c3 = coefficients[0], coefficients[1], coefficients[2], coefficients[3]
    thrust = command / UINT16_MAX * thrust_max
    p = -c2 / (3.0 * c3)
    q = p * p * p + (c2 * c1 - 3.0 * c3 * (c0 - thrust)) / (6.0 * c3 * c3)
    r = c1 / (3.0 * c3)
    s = r - p * p
    qrp = ca.sqrt(q * q + s * s * s)
    voltage = _cbrt(q + qrp) + _cbrt(q - qrp) + p
    ratio = trunc(UINT16_MAX * voltage / supply_voltage, quantise=quantise)
    return ca.if_else(thrust < thrust_min, 0.0, ratio)


def power_cap(commands: Sym) -> Sym:
    """``powerDistributionCap`` with no idle thrust: if the largest command exceeds 65535,
    every command is lowered by the excess (the mixer's differences kept); then each is at
    least 0.  (4,) PWM values 0..65535."""
    highest = ca.fmax(ca.fmax(ca.fmax(commands[0], commands[1]), ca.fmax(commands[2], commands[3])),
                      0.0)
    reduction = ca.if_else(highest > UINT16_MAX, highest - UINT16_MAX, 0.0)
    return ca.fmax(commands - reduction, 0.0)


def pwm_duty(pwm: Sym, bits: Sym, *, quantise: bool = True) -> Sym:
    """The duty cycle [0, 1) of a brushed motor's timer for the 16-bit ratio ``pwm``
    (motors.c ``motorsConv16ToBits``: the ratio shifted to ``bits`` bits, the timer's
    period 2^bits counts; motors.h MOTORS_PWM_BITS = 8); ``quantise`` False: ``pwm / 65535``,
    the ratio battery compensation assumes."""
    if not quantise:
        return pwm / UINT16_MAX
    return ca.floor(pwm / 2.0 ** (16.0 - bits)) / (2.0 ** bits)
