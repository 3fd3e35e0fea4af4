"""The inner loop on CasADi symbols: a_cmd + yaw_cmd -> four motor thrust commands.

Design (docs/quadcopter.md):

1. **Acceleration limits** (:func:`limit_specific_thrust`): ``A = a_cmd + g e_z`` is
   the specific thrust the body must produce.  Its vertical part is clamped so that
   ``m A_z`` lies in the collective-thrust range; then (vertical priority) its
   horizontal part is scaled down so that the tilt ``atan(|A_h| / A_z) <= tilt_max``
   and ``m |A| <= collective_thrust_max``.
2. **Differential flatness** (:func:`desired_rotation`): the body z axis is
   ``b3d = A / |A|``; the heading ``yaw_cmd`` fixes ``b1d`` (Mellinger & Kumar 2011).
3. **Collective thrust** (:func:`collective_thrust`): ``f = m A · b3`` (Lee, Leok &
   McClamroch 2010), clamped to the collective range.
4. **Attitude** (:func:`attitude_torque`): the Crazyflie firmware's cascade, attitude P
   -> body-rate PD, on a geometric SO(3) error (Lee et al. 2010): rate set-point
   ``w_d = -K_a e_R``, angular-acceleration command ``alpha = K_w (w_d - w) - K_d w'``
   (the rate loop's D term, on the measured rate: ``w'`` from the motor thrusts, see
   :func:`angular_acceleration`), torque ``tau = I alpha + w × I w``; per-axis gains
   (roll/pitch, yaw) and a tilt-prioritised error: roll/pitch from the reduced attitude
   ``Rᵀ(b3d × b3)``, yaw from the z component of ``½ vee(R_dᵀ R - Rᵀ R_d)``.
5. **Allocation** (:func:`allocate`): X-frame mixer inverse; the yaw torque yields
   first (clamped to what the motors can add without leaving their range, never
   beyond zero), then every motor command is clamped to its range.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ._quad_params import PARAMETER_NAMES
from ._rotations import vee

__all__ = [
    "QuadSymbols",
    "allocate",
    "allocation_matrix",
    "angular_acceleration",
    "attitude_torque",
    "collective_thrust",
    "desired_rotation",
    "inner_loop_thrusts",
    "limit_specific_thrust",
]

# Motor layout of the Crazyflie (firmware power_distribution_quadrotor.c), body frame
# x forward, y left: M1 front-right, M2 rear-right, M3 rear-left, M4 front-left.
# Position signs (x, y) and spin: M1, M3 turn counter-clockwise seen from above
# (reaction torque -z), M2, M4 clockwise (reaction torque +z).
MOTOR_X_SIGN = (1.0, -1.0, -1.0, 1.0)
MOTOR_Y_SIGN = (-1.0, -1.0, 1.0, 1.0)
MOTOR_YAW_SIGN = (-1.0, 1.0, -1.0, 1.0)

_TINY = 1e-12  # regularises |A_h| at 0 (value bias 1e-24 relative, derivative finite)


@dataclass(frozen=True, slots=True)
class QuadSymbols:
    """Named views (CasADi scalars) of the parameter vector ``p``."""

    mass: ca.SX
    gravity: ca.SX
    inertia: ca.SX  # (3, 3) symmetric inertia tensor, body frame [kg.m2]
    arm: ca.SX
    torque_coeff: ca.SX
    motor_tau: ca.SX
    motor_thrust_min: ca.SX
    motor_thrust_max: ca.SX
    collective_thrust_min: ca.SX
    collective_thrust_max: ca.SX
    tilt_max: ca.SX
    k_att: ca.SX  # (3,) attitude gains (roll, pitch, yaw): rate set-point per rad [1/s]
    k_rate: ca.SX  # (3,) body-rate gains [1/s]
    k_rate_d: ca.SX  # (3,) rate-derivative (angular-acceleration) gains [1]
    init_pos: ca.SX
    init_vel: ca.SX
    init_yaw: ca.SX
    drag: ca.SX  # (3,) drag per unit mass on the body-frame airspeed [1/s]

    @staticmethod
    def of(p: ca.SX) -> QuadSymbols:
        """Split ``p`` (ordered as ``PARAMETER_NAMES``) into named symbols."""
        k = {name: i for i, name in enumerate(PARAMETER_NAMES)}

        def vec(*names: str) -> ca.SX:
            return ca.vertcat(*(p[k[n]] for n in names))

        xx, yy, zz = (p[k[f"inertia.{c}"]] for c in ("xx", "yy", "zz"))
        xy, xz, yz = (p[k[f"inertia_products.{c}"]] for c in ("xy", "xz", "yz"))
        inertia = ca.vertcat(ca.horzcat(xx, xy, xz), ca.horzcat(xy, yy, yz),
                             ca.horzcat(xz, yz, zz))
        return QuadSymbols(
            mass=p[k["mass"]], gravity=p[k["gravity"]], inertia=inertia,
            arm=p[k["arm"]], torque_coeff=p[k["torque_coeff"]],
            motor_tau=p[k["motor_tau"]],
            motor_thrust_min=p[k["motor_thrust_min"]],
            motor_thrust_max=p[k["motor_thrust_max"]],
            collective_thrust_min=p[k["collective_thrust_min"]],
            collective_thrust_max=p[k["collective_thrust_max"]],
            tilt_max=p[k["tilt_max"]],
            k_att=vec("att_p", "att_p", "yaw_p"),
            k_rate=vec("att_rate_p", "att_rate_p", "yaw_rate_p"),
            k_rate_d=vec("att_rate_d", "att_rate_d", "yaw_rate_d"),
            init_pos=vec("init_pos.x", "init_pos.y", "init_pos.z"),
            init_vel=vec("init_vel.x", "init_vel.y", "init_vel.z"),
            init_yaw=p[k["init_yaw"]],
            drag=vec("drag_xy", "drag_xy", "drag_z"),
        )


def _clamp(x: ca.SX, lo: ca.SX, hi: ca.SX) -> ca.SX:
    return ca.fmin(ca.fmax(x, lo), hi)


def limit_specific_thrust(a_cmd: ca.SX, s: QuadSymbols) -> ca.SX:
    """Limited ``A = a_cmd + g e_z`` (3,) [m/s2]: tilt <= tilt_max, thrust in range."""
    a_lo = s.collective_thrust_min / s.mass
    a_hi = s.collective_thrust_max / s.mass
    a_z = _clamp(a_cmd[2] + s.gravity, a_lo, a_hi)
    h_tilt = a_z * ca.tan(s.tilt_max)
    h_thrust = ca.sqrt(ca.fmax(a_hi * a_hi - a_z * a_z, 0.0))
    h_max = ca.fmin(h_tilt, h_thrust)
    h_norm = ca.sqrt(a_cmd[0] * a_cmd[0] + a_cmd[1] * a_cmd[1] + _TINY * _TINY)
    scale = ca.fmin(1.0, h_max / h_norm)
    return ca.vertcat(scale * a_cmd[0], scale * a_cmd[1], a_z)


def desired_rotation(spec_thrust: ca.SX, yaw_cmd: ca.SX) -> ca.SX:
    """Desired body→world rotation (3, 3): z axis along ``spec_thrust``, heading yaw."""
    # Scaled before the norm so that |A| cannot overflow (A_z = 6e298 m/s2 for a 1e-300 kg
    # vehicle): the same unit vector to round-off, never inf/inf.
    big = ca.fmax(ca.fmax(ca.fabs(spec_thrust[0]), ca.fabs(spec_thrust[1])),
                  ca.fabs(spec_thrust[2]))
    scaled = spec_thrust / big
    b3 = scaled / ca.norm_2(scaled)
    b1c = ca.vertcat(ca.cos(yaw_cmd), ca.sin(yaw_cmd), 0.0)
    b2 = ca.cross(b3, b1c)
    b2 = b2 / ca.norm_2(b2)
    b1 = ca.cross(b2, b3)
    return ca.horzcat(b1, b2, b3)


def collective_thrust(spec_thrust: ca.SX, rot: ca.SX, s: QuadSymbols) -> ca.SX:
    """Collective thrust command ``m A · b3`` clamped to its range [N]."""
    f = s.mass * ca.dot(spec_thrust, rot[:, 2])
    return _clamp(f, s.collective_thrust_min, s.collective_thrust_max)


def angular_acceleration(torque: ca.SX, omega: ca.SX, s: QuadSymbols) -> ca.SX:
    """Euler's equation ``w' = I⁻¹ (tau - w × I w)`` (3,) [rad/s2], body frame."""
    return ca.solve(s.inertia, torque - ca.cross(omega, s.inertia @ omega))


def attitude_torque(rot: ca.SX, rot_d: ca.SX, omega: ca.SX, torque: ca.SX,
                    s: QuadSymbols) -> ca.SX:
    """Body torque command (3,) [N.m] of the cascade attitude P -> rate PD controller.

    ``torque`` (3,) [N.m] is the torque the motors produce now (from their thrust
    states): the rate loop's D term acts on the angular acceleration it causes.
    """
    # Tilt first: the reduced-attitude error Rᵀ(b3d × b3) (no yaw in it) for roll and
    # pitch, the z component of Lee's ½ vee(R_dᵀR - RᵀR_d) for yaw.  Both equal Lee's
    # error to first order, but a large heading error cannot tilt the body.
    e_tilt = rot.T @ ca.cross(rot_d[:, 2], rot[:, 2])
    e_yaw = 0.5 * vee(rot_d.T @ rot - rot.T @ rot_d)[2]
    e_r = ca.vertcat(e_tilt[0], e_tilt[1], e_yaw)
    omega_d = -s.k_att * e_r
    alpha = s.k_rate * (omega_d - omega) - s.k_rate_d * angular_acceleration(torque, omega, s)
    return s.inertia @ alpha + ca.cross(omega, s.inertia @ omega)


def allocation_matrix(s: QuadSymbols) -> ca.SX:
    """``[f, tau_x, tau_y, tau_z] = B @ T`` (4, 4) for motor thrusts T (4,) [N]."""
    a = s.arm / ca.sqrt(2.0)
    rows = [
        [1.0, 1.0, 1.0, 1.0],
        [a * y for y in MOTOR_Y_SIGN],  # tau_x = sum(y_i T_i)
        [-a * x for x in MOTOR_X_SIGN],  # tau_y = -sum(x_i T_i)
        [s.torque_coeff * c for c in MOTOR_YAW_SIGN],
    ]
    return ca.vertcat(*(ca.horzcat(*row) for row in rows))


def allocate(f: ca.SX, tau: ca.SX, s: QuadSymbols) -> ca.SX:
    """Motor thrust commands (4,) [N] for collective ``f`` and torque ``tau``.

    Exact inverse of :func:`allocation_matrix` when nothing saturates; otherwise the
    yaw torque is reduced first, then each motor command is clamped.
    """
    a = s.arm / ca.sqrt(2.0)
    base = [f / 4.0 + y * tau[0] / (4.0 * a) - x * tau[1] / (4.0 * a)
            for x, y in zip(MOTOR_X_SIGN, MOTOR_Y_SIGN)]
    gain = 1.0 / (4.0 * s.torque_coeff)  # motor thrust per unit yaw torque (signed)
    lo, hi = -ca.inf, ca.inf
    for t0, c in zip(base, MOTOR_YAW_SIGN):
        room_up, room_down = (s.motor_thrust_max - t0) / gain, (s.motor_thrust_min - t0) / gain
        if c > 0:
            lo, hi = ca.fmax(lo, room_down), ca.fmin(hi, room_up)
        else:
            lo, hi = ca.fmax(lo, -room_up), ca.fmin(hi, -room_down)
    tau_z = _clamp(tau[2], ca.fmin(lo, 0.0), ca.fmax(hi, 0.0))
    return ca.vertcat(*(_clamp(t0 + c * gain * tau_z, s.motor_thrust_min, s.motor_thrust_max)
                        for t0, c in zip(base, MOTOR_YAW_SIGN)))


def inner_loop_thrusts(a_cmd: ca.SX, yaw_cmd: ca.SX, rot: ca.SX, omega: ca.SX,
                       thrust: ca.SX, s: QuadSymbols) -> ca.SX:
    """The whole inner loop: motor thrust commands (4,) [N] from the commands and state
    (``thrust`` (4,) [N]: the motors' present thrusts)."""
    spec = limit_specific_thrust(a_cmd, s)
    rot_d = desired_rotation(spec, yaw_cmd)
    f = collective_thrust(spec, rot, s)
    torque = (allocation_matrix(s) @ thrust)[1:4]
    return allocate(f, attitude_torque(rot, rot_d, omega, torque, s), s)
