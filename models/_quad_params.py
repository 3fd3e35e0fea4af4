"""Crazyflie 2.1 parameters of the quadcopter model, with their units and sources.

:class:`QuadcopterParams` holds the physical constants, the inner-loop gains and limits
and the initial state.  Each scalar becomes one FMU parameter (the model's ``p``
vector) named as in :data:`PARAMETER_NAMES`, e.g. ``mass``, ``inertia.xx``,
``init_pos.x``; :meth:`QuadcopterParams.with_overrides` accepts those names as well
as the field names.

Sources (cited next to each default):

* [BC]  Bitcraze, "Crazyflie 2.1 datasheet/product page": takeoff weight 27 g,
  92 mm motor-to-motor diagonal (so 46 mm centre to motor).
* [F15] J. Förster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter",
  BSc thesis, ETH Zürich, 2015: the full inertia tensor (diagonal and products of
  inertia), thrust curve, torque/thrust ratio (he also identifies the motors' transfer
  function, PWM to rotor speed; its time constant is not used here, see [RP]).  The
  Crazyflie firmware carries his numbers in ``physical_constants.c``
  (``CRAZYFLIE_INERTIA`` rounded to 16.6/16.6/29.3e-6 with products 0.83/0.72/1.8e-6;
  ``PWM_TO_THRUST_a = 0.091492681``, ``PWM_TO_THRUST_b = 0.067673604`` for PWM in
  [0, 1]; ``THRUST_TO_TORQUE_m = 0.005964552`` m).
* [RP]  RotorPy (Folk, Paulos, Kumar, 2023), ``rotorpy/vehicles/crazyflie_params.py``
  (2025): motor response time ``tau_m = 0.072`` s (earlier versions had 0.005, then
  0.015 s); drag coefficients ``k_d = 1.02506e-6``, ``k_z = 7.553e-7`` kg/rad and
  ``k_eta = 2.3e-8`` N/(rad/s)^2.  RotorPy's 0.072 s follows the data-driven
  identification of Eschmann, Albani & Loianno, "Data-Driven System Identification of
  Quadrotors Subject to Motor Delays", IROS 2024 (arXiv:2404.07837).
* [DM]  drone-models (utiasDSL), ``so_rpy_rotor/params.toml``, ``cf2x_L250``: identified
  collective-thrust time constant ``thrust_time_coef = 0.1108`` s (0.0654 s for
  ``cf2x_P250``): the same order as [RP]; and the identified closed attitude loop of a
  stock-firmware Crazyflie, ``rpy'' = -257.2 rpy - 20.2 rpy' + 207.1 rpy_cmd``
  (natural frequency 16.0 rad/s, damping 0.63, -3 dB bandwidth 17.8 rad/s).
* [FW]  Crazyflie firmware, ``position_controller_pid.c``: roll/pitch limits
  ``rLimit = pLimit = 20`` deg; ``attitude_pid_controller.c``: the cascade attitude P
  -> body-rate PID that :mod:`._inner_loop` reproduces.
* [BMI] Bosch Sensortec, "BMI088 data sheet", BST-BMI088-DS001 (rev. 1.3, 2018), the
  Crazyflie 2.1's IMU: accelerometer output noise density 175 ug/sqrt(Hz) (typ.), gyroscope
  output noise density 0.014 deg/s/sqrt(Hz) (typ.); zero-g offset +-20 mg, zero-rate
  offset +-1 deg/s (typ.) — bounds, not values, so the biases default to 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ATTITUDE_POLE",
    "YAW_POLE",
    "inertia_matrix",
    "triple_pole_gains",
    "PARAMETER_NAMES",
    "QuadcopterParams",
    "QuadcopterParamsError",
    "ParameterInfo",
    "parameter_table",
]

GRAVITY = 9.81  # m/s2, the project convention (docs/conventions.md)

# [F15] thrust of one motor at full PWM: a + b (PWM normalised to [0, 1]) [N].
_MOTOR_THRUST_MAX = 0.091492681 + 0.067673604
# [RP] first-order motor response time [s].
_MOTOR_TAU = 0.072
# [F15] identified inertia tensor [kg.m2]: diagonal (xx, yy, zz), products (xy, xz, yz).
_INERTIA = (16.571710e-6, 16.655602e-6, 29.261652e-6)
_INERTIA_PRODUCTS = (0.830806e-6, 0.718277e-6, 1.800197e-6)
# [RP] linear rotor drag per unit mass at hover: k * (4 hover rotor speeds) / mass, the
# hover rotor speed sqrt(m g / (4 k_eta)) = 1696.8 rad/s for 27 g.
_HOVER_ROTOR_SPEED = math.sqrt(0.027 * GRAVITY / (4.0 * 2.3e-8))
_DRAG_XY = 1.02506e-6 * 4.0 * _HOVER_ROTOR_SPEED / 0.027
_DRAG_Z = 7.553e-7 * 4.0 * _HOVER_ROTOR_SPEED / 0.027
# Inner-loop design (docs/quadcopter.md): per axis the cascade attitude P -> rate PD with
# angular-acceleration feedback gives tau s^3 + (1 + k_d) s^2 + k_w s + k_w k_a; all three
# poles at -p (critically damped).  Roll/pitch: p = 35 rad/s, the triple pole whose
# -3 dB bandwidth (p sqrt(2^(1/3) - 1) = 17.8 rad/s) is the identified closed-loop
# bandwidth of the stock firmware [DM]; yaw: p = 10 rad/s (5x less torque authority).
ATTITUDE_POLE = 35.0  # rad/s
YAW_POLE = 10.0  # rad/s


def triple_pole_gains(motor_tau: float, pole: float) -> tuple[float, float, float]:
    """``(k_a, k_w, k_d)`` placing all roots of ``tau s^3 + (1 + k_d) s^2 + k_w s + k_w k_a``
    at ``-pole``: ``k_d = 3 tau p - 1``, ``k_w = 3 tau p^2``, ``k_a = p / 3``.

    ``k_a`` [1/s] is the attitude gain (rate set-point per rad), ``k_w`` [1/s] the body-rate
    gain, ``k_d`` [1] the angular-acceleration (rate-derivative) gain.
    """
    return pole / 3.0, 3.0 * motor_tau * pole * pole, 3.0 * motor_tau * pole - 1.0


_ATT = triple_pole_gains(_MOTOR_TAU, ATTITUDE_POLE)
_YAW = triple_pole_gains(_MOTOR_TAU, YAW_POLE)
# [BMI] noise densities in SI: 175e-6 g0 (g0 = 9.80665 m/s2) and 0.014 deg/s.
_ACC_NOISE_DENSITY = 175e-6 * 9.80665  # m/s2/sqrt(Hz) = 1.716e-3
_GYRO_NOISE_DENSITY = math.radians(0.014)  # rad/s/sqrt(Hz) = 2.443e-4
_SEED_LIMIT = 2.0**53


class QuadcopterParamsError(ValueError):
    """A quadcopter parameter is unknown or has an invalid value.

    ``problems``: every problem found, each ``(fields, message)`` with the names of the
    :class:`QuadcopterParams` fields it concerns (the first the most to blame); the
    message joins them.
    """

    def __init__(self, message: str, problems: tuple[tuple[tuple[str, ...], str], ...] = ()) -> None:
        super().__init__(message)
        self.problems: tuple[tuple[tuple[str, ...], str], ...] = problems or (((), message),)


@dataclass(frozen=True, slots=True)
class ParameterInfo:
    """One FMU parameter: its FMI name, the field (and component) it comes from."""

    name: str
    field: str
    index: int | None
    unit: str
    description: str


@dataclass(frozen=True, slots=True)
class QuadcopterParams:
    """Quadcopter + inner-loop parameters (SI units), Crazyflie 2.1 defaults.

    Vectors are ``(x, y, z)`` tuples in the world frame (ENU) for the initial state
    and the body frame (x forward, y left, z up) for the inertia diagonal.
    Raises :class:`QuadcopterParamsError` when a value is not finite or violates a
    constraint (e.g. ``'mass' must be > 0 (got -1.0)``).
    """

    init_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, world frame
    init_vel: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s, world frame
    init_yaw: float = 0.0  # rad, heading about world +Z
    # kg: [BC] takeoff weight 27 g with battery; add ~3-7 g for decks (e.g. Loco deck).
    mass: float = 0.027
    gravity: float = GRAVITY  # m/s2
    # kg.m2: [F15] identified inertia tensor, diagonal (Ixx, Iyy, Izz) and products of
    # inertia (Ixy, Ixz, Iyz), body frame (the products are 3-8 % of the diagonal).
    inertia: tuple[float, float, float] = _INERTIA
    inertia_products: tuple[float, float, float] = _INERTIA_PRODUCTS
    # m: [BC] centre of mass to motor axis (92 mm diagonal / 2); X frame, so the
    # roll/pitch moment arm is arm / sqrt(2) = 32.5 mm.
    arm: float = 0.046
    # m: [F15] rotor drag torque per unit thrust, tau_z = torque_coeff * T.  (The
    # rotor-speed thrust coefficient of [F15], C_T ~ 3.16e-10 N/rpm^2, is not needed:
    # the motor states are thrusts.)
    torque_coeff: float = 0.005964552
    motor_tau: float = _MOTOR_TAU  # s: [RP] first-order motor lag T' = (T_cmd - T)/tau
    motor_thrust_min: float = 0.0  # N: brushed motors do not reverse
    motor_thrust_max: float = _MOTOR_THRUST_MAX  # N: [F15] full PWM, ~0.159 N
    # N: inner-loop collective limits, 10 % / 90 % of 4 * motor_thrust_max (the top
    # 10 % is kept for attitude torques); max vertical acceleration ~ 11.4 m/s2.
    collective_thrust_min: float = 0.1 * 4.0 * _MOTOR_THRUST_MAX
    collective_thrust_max: float = 0.9 * 4.0 * _MOTOR_THRUST_MAX
    tilt_max: float = math.radians(20.0)  # rad: [FW] 20 deg roll/pitch limit
    # Cascade (docs/quadcopter.md): rate set-point w_d = -att_p e_R, angular acceleration
    # command att_rate_p (w_d - w) - att_rate_d w'; design: triple pole at ATTITUDE_POLE.
    att_p: float = _ATT[0]  # 1/s: roll/pitch attitude gain (rate set-point per rad)
    att_rate_p: float = _ATT[1]  # 1/s: roll/pitch body-rate gain
    att_rate_d: float = _ATT[2]  # 1: roll/pitch rate-derivative (angular acc.) gain
    yaw_p: float = _YAW[0]  # 1/s: yaw attitude gain
    yaw_rate_p: float = _YAW[1]  # 1/s: yaw body-rate gain
    yaw_rate_d: float = _YAW[2]  # 1: yaw rate-derivative gain
    # 1/s: linear rotor drag per unit mass, body frame, on the airspeed v - wind:
    # a_drag = -R diag(drag_xy, drag_xy, drag_z) R^T (v - wind); [RP] at hover for 27 g.
    drag_xy: float = _DRAG_XY
    drag_z: float = _DRAG_Z
    # IMU outputs imu.acc.* (specific force) and imu.gyro.* (body rate), docs/realism.md:
    # white noise of these densities [BMI], each output sample the mean over the last
    # communication step (std density / sqrt(h)), plus a constant bias (body frame).
    imu_acc_noise_density: float = _ACC_NOISE_DENSITY  # m/s2/sqrt(Hz)
    imu_gyro_noise_density: float = _GYRO_NOISE_DENSITY  # rad/s/sqrt(Hz)
    imu_acc_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m/s2, body frame
    imu_gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)  # rad/s, body frame
    imu_seed: float = 0.0  # seed of the IMU noise: an integer in [0, 2^53)

    def __post_init__(self) -> None:
        for name in _VECTOR_PARAMS:
            object.__setattr__(self, name, _as_vector3(name, getattr(self, name)))
        for f in fields(self):
            if f.name not in _VECTOR_PARAMS:
                object.__setattr__(self, f.name, _as_real(f.name, getattr(self, f.name)))
        _validate(self)

    def with_overrides(self, **overrides: Any) -> QuadcopterParams:
        """A copy with some values replaced, by field name or FMI parameter name.

        ``p.with_overrides(mass=0.03, inertia=(1.4e-5, 1.4e-5, 2.2e-5))`` or
        ``p.with_overrides(**{"init_pos.x": 1.0, "tilt_max": 0.5})``.  Raises
        :class:`QuadcopterParamsError` for an unknown name or an invalid value.
        """
        changes: dict[str, Any] = {}
        by_name = {info.name: info for info in parameter_table()}
        field_names = {f.name for f in fields(self)}
        for key, value in overrides.items():
            if key in field_names:
                changes[key] = value
                continue
            info = by_name.get(key)
            if info is None or info.index is None:
                known = ", ".join(sorted(field_names | set(by_name)))
                raise QuadcopterParamsError(
                    f"unknown quadcopter parameter {key!r} (known: {known})")
            vec = list(changes.get(info.field, getattr(self, info.field)))
            vec[info.index] = _as_real(key, value)
            changes[info.field] = tuple(vec)
        return replace(self, **changes)

    def values(self) -> tuple[float, ...]:
        """The parameter vector ``p`` in :data:`PARAMETER_NAMES` order."""
        out: list[float] = []
        for info in parameter_table():
            value = getattr(self, info.field)
            out.append(float(value if info.index is None else value[info.index]))
        return tuple(out)


_VECTOR_PARAMS: dict[str, tuple[tuple[str, ...], str, str]] = {
    "init_pos": (("x", "y", "z"), "m", "initial position, world frame"),
    "init_vel": (("x", "y", "z"), "m/s", "initial velocity, world frame"),
    "inertia": (("xx", "yy", "zz"), "kg.m2", "moment of inertia, body frame"),
    "inertia_products": (("xy", "xz", "yz"), "kg.m2", "product of inertia, body frame"),
    "imu_acc_bias": (("x", "y", "z"), "m/s2", "IMU: accelerometer bias, body frame"),
    "imu_gyro_bias": (("x", "y", "z"), "rad/s", "IMU: gyroscope bias, body frame"),
}

_SCALAR_PARAMS: dict[str, tuple[str, str]] = {
    "init_yaw": ("rad", "initial heading about world +Z"),
    "mass": ("kg", "total mass"),
    "gravity": ("m/s2", "gravitational acceleration, along world -Z"),
    "arm": ("m", "distance centre of mass to motor axis (X configuration)"),
    "torque_coeff": ("m", "rotor drag torque per unit thrust"),
    "motor_tau": ("s", "motor time constant (first-order lag)"),
    "motor_thrust_min": ("N", "minimum thrust of one motor"),
    "motor_thrust_max": ("N", "maximum thrust of one motor"),
    "collective_thrust_min": ("N", "inner loop: minimum collective thrust command"),
    "collective_thrust_max": ("N", "inner loop: maximum collective thrust command"),
    "tilt_max": ("rad", "inner loop: maximum tilt of the commanded thrust axis"),
    "att_p": ("1/s", "inner loop: roll/pitch attitude gain (rate set-point per rad)"),
    "att_rate_p": ("1/s", "inner loop: roll/pitch body-rate gain"),
    "att_rate_d": ("1", "inner loop: roll/pitch angular-acceleration (rate D) gain"),
    "yaw_p": ("1/s", "inner loop: yaw attitude gain (rate set-point per rad)"),
    "yaw_rate_p": ("1/s", "inner loop: yaw body-rate gain"),
    "yaw_rate_d": ("1", "inner loop: yaw angular-acceleration (rate D) gain"),
    "drag_xy": ("1/s", "aerodynamic drag per unit mass on the body-x/y airspeed"),
    "drag_z": ("1/s", "aerodynamic drag per unit mass on the body-z airspeed"),
    "imu_acc_noise_density": ("m/s2/sqrt(Hz)", "IMU: accelerometer white-noise density"),
    "imu_gyro_noise_density": ("rad/s/sqrt(Hz)", "IMU: gyroscope white-noise density"),
    "imu_seed": ("1", "IMU: seed of the noise, an integer in [0, 2^53)"),
}


def parameter_table() -> tuple[ParameterInfo, ...]:
    """Every FMU parameter in ``p`` order, with unit and description."""
    rows: list[ParameterInfo] = []
    for f in fields(QuadcopterParams):
        if f.name in _VECTOR_PARAMS:
            comps, unit, desc = _VECTOR_PARAMS[f.name]
            rows.extend(ParameterInfo(f"{f.name}.{c}", f.name, k, unit, f"{desc} ({c})")
                        for k, c in enumerate(comps))
        else:
            unit, desc = _SCALAR_PARAMS[f.name]
            rows.append(ParameterInfo(f.name, f.name, None, unit, desc))
    return tuple(rows)


PARAMETER_NAMES: tuple[str, ...] = tuple(info.name for info in parameter_table())


def _as_real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise QuadcopterParamsError(f"{name!r} must be a real number (got {value!r})")
    x = float(value)
    if not math.isfinite(x):
        raise QuadcopterParamsError(f"{name!r} must be finite (got {x!r})")
    return x


def _as_vector3(name: str, value: Any) -> tuple[float, float, float]:
    try:
        items = tuple(value)
    except TypeError:
        raise QuadcopterParamsError(
            f"{name!r} must be a sequence of 3 numbers (got {value!r})") from None
    if len(items) != 3:
        raise QuadcopterParamsError(f"{name!r} must have 3 components (got {len(items)})")
    x, y, z = (_as_real(f"{name}[{k}]", v) for k, v in enumerate(items))
    return (x, y, z)


Found = list[tuple[tuple[str, ...], str]]


def _positive_problems(p: QuadcopterParams) -> Found:
    out: Found = []
    for name in ("mass", "gravity", "arm", "torque_coeff", "motor_tau",
                 "att_p", "att_rate_p", "yaw_p", "yaw_rate_p"):
        value = getattr(p, name)
        if not value > 0.0:
            out.append(((name,), f"{name!r} must be > 0 (got {value!r})"))
    for name in ("drag_xy", "drag_z", "imu_acc_noise_density", "imu_gyro_noise_density"):
        value = getattr(p, name)
        if not value >= 0.0:
            out.append(((name,), f"{name!r} must be >= 0 (got {value!r})"))
    if not (0.0 <= p.imu_seed < _SEED_LIMIT and p.imu_seed == math.floor(p.imu_seed)):
        out.append((("imu_seed",), f"'imu_seed' must be an integer in [0, 2^53) (got {p.imu_seed!r})"))
    return out


def _body_problems(p: QuadcopterParams) -> Found:
    out: Found = []
    for k, value in enumerate(p.inertia):
        if not value > 0.0:
            out.append((("inertia",), f"'inertia[{k}]' must be > 0 (got {value!r})"))
    if not out:
        eig = min(np.linalg.eigvalsh(inertia_matrix(p)))
        if not eig > 0.0:
            out.append((("inertia_products", "inertia"), "the inertia tensor (inertia, "
                        f"inertia_products) must be positive definite (smallest eigenvalue "
                        f"{eig!r} kg.m2)"))
    if not 0.0 < p.tilt_max < math.pi / 2:
        out.append((("tilt_max",), f"'tilt_max' must be in (0, pi/2) rad (got {p.tilt_max!r})"))
    return out


def _thrust_problems(p: QuadcopterParams) -> Found:
    out: Found = []
    checks = (
        (0.0 <= p.motor_thrust_min, ("motor_thrust_min",),
         f"'motor_thrust_min' must be >= 0 (got {p.motor_thrust_min!r})"),
        (p.motor_thrust_min < p.motor_thrust_max, ("motor_thrust_max", "motor_thrust_min"),
         f"'motor_thrust_max' must be > motor_thrust_min = {p.motor_thrust_min!r} "
         f"(got {p.motor_thrust_max!r})"),
        (4.0 * p.motor_thrust_min <= p.collective_thrust_min, ("collective_thrust_min", "motor_thrust_min"),
         f"'collective_thrust_min' must be >= 4 * motor_thrust_min = "
         f"{4.0 * p.motor_thrust_min!r} (got {p.collective_thrust_min!r})"),
        (p.collective_thrust_max <= 4.0 * p.motor_thrust_max, ("collective_thrust_max", "motor_thrust_max"),
         f"'collective_thrust_max' must be <= 4 * motor_thrust_max = "
         f"{4.0 * p.motor_thrust_max!r} (got {p.collective_thrust_max!r})"),
    )
    out += [(names, message) for ok, names, message in checks if not ok]
    weight = p.mass * p.gravity
    if p.mass > 0 and p.gravity > 0 and not p.collective_thrust_min < weight < p.collective_thrust_max:
        out.append((("mass", "gravity", "collective_thrust_min", "collective_thrust_max"),
                    f"the weight mass * gravity = {weight!r} N must lie strictly between "
                    f"'collective_thrust_min' = {p.collective_thrust_min!r} and "
                    f"'collective_thrust_max' = {p.collective_thrust_max!r} (else no hover)"))
    return out


def _gain_problems(p: QuadcopterParams) -> Found:
    # Routh-Hurwitz of tau s^3 + (1 + k_d) s^2 + k_w s + k_w k_a (k_w, k_a > 0 above):
    # stable iff 1 + k_d > tau k_a.
    out: Found = []
    for ka, kd in (("att_p", "att_rate_d"), ("yaw_p", "yaw_rate_d")):
        bound = p.motor_tau * getattr(p, ka) - 1.0
        if not getattr(p, kd) > bound:
            out.append(((kd, ka, "motor_tau"),
                        f"{kd!r} must be > motor_tau * {ka} - 1 = {bound!r} for a stable inner "
                        f"loop (got {getattr(p, kd)!r})"))
    return out


def _validate(p: QuadcopterParams) -> None:
    """Raise :class:`QuadcopterParamsError` listing every violated constraint."""
    found = [*_positive_problems(p), *_body_problems(p), *_thrust_problems(p), *_gain_problems(p)]
    if found:
        raise QuadcopterParamsError("; ".join(message for _, message in found), tuple(found))


def inertia_matrix(p: QuadcopterParams) -> NDArray[np.float64]:
    """The symmetric inertia tensor (3, 3) [kg.m2] of ``p``, body frame."""
    (xx, yy, zz), (xy, xz, yz) = p.inertia, p.inertia_products
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
