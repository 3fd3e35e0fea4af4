"""The quadcopter's IMU: what its accelerometer and gyroscope read, with seeded noise.

Outputs (body frame, x forward, y left, z up)::

    imu.acc  = R^T (a - g_vec) + b_a + rho_a w_a      specific force [m/s2]
    imu.gyro = omega + b_g + rho_g w_g               angular rate [rad/s]

with ``a`` the vehicle's acceleration (p''), ``g_vec = (0, 0, -g)`` (so a hovering vehicle
reads +g on z), the biases ``b`` constant parameters, ``rho`` the noise densities and
``w`` the FMU's noise states: after every communication step of length h the FMU draws
them N(0, 1/h), so each noise sample is the mean over the step of white noise of density
rho (std rho / sqrt(h): the datasheet's density read as the intensity of continuous white
noise, as Kalibr's IMU model reads it).  The noise-free part is the value at the
communication point (not averaged over the step).  Because the specific force is thrust
and drag over mass, R^T (a - g_vec) = (0, 0, sum T / m) - D R^T (v - wind): it depends on
the wind input (direct feedthrough), as a real accelerometer's does.
"""

from __future__ import annotations

import casadi as ca

from ._quad_params import PARAMETER_NAMES
from ._spec import Variable

__all__ = ["IMU_OUTPUT_NAMES", "IMU_NOISE_STATE_NAMES", "imu_outputs", "imu_output_variables",
           "imu_state_variables"]

_VEC = ("x", "y", "z")
IMU_OUTPUT_NAMES = (*(f"imu.acc.{c}" for c in _VEC), *(f"imu.gyro.{c}" for c in _VEC))
# The noise samples (w_a, w_g) and the count of steps drawn: states the FMU writes.
IMU_NOISE_STATE_NAMES = (*(f"imu.noise.acc.{c}" for c in _VEC),
                         *(f"imu.noise.gyro.{c}" for c in _VEC), "imu.noise.steps")


def _param(p: ca.SX, name: str) -> ca.SX:
    return p[PARAMETER_NAMES.index(name)]


def _vec(p: ca.SX, name: str) -> ca.SX:
    return ca.vertcat(*(_param(p, f"{name}.{c}") for c in _VEC))


def imu_outputs(*, specific_force_body: ca.SX, omega: ca.SX, noise: ca.SX, p: ca.SX) -> ca.SX:
    """(6,) ``imu.acc.*`` then ``imu.gyro.*`` (module docstring).

    Args:
        specific_force_body: (3,) R^T (a - g_vec) [m/s2], noise-free.
        omega: (3,) body angular rate [rad/s].
        noise: (6,) the FMU's noise states (N(0, 1/h) each, 0 before the first step).
        p: the parameter vector, ordered as ``PARAMETER_NAMES``.
    """
    acc = (specific_force_body + _vec(p, "imu_acc_bias")
           + _param(p, "imu_acc_noise_density") * noise[0:3])
    gyro = omega + _vec(p, "imu_gyro_bias") + _param(p, "imu_gyro_noise_density") * noise[3:6]
    return ca.vertcat(acc, gyro)


def imu_output_variables() -> tuple[Variable, ...]:
    """The FMU output variables of :func:`imu_outputs`, with units and descriptions."""
    acc = tuple(Variable(f"imu.acc.{c}", "m/s2", 0.0,
                         f"IMU: specific force, body frame ({c}); +g on z at hover") for c in _VEC)
    gyro = tuple(Variable(f"imu.gyro.{c}", "rad/s", 0.0, f"IMU: angular rate, body frame ({c})")
                 for c in _VEC)
    return (*acc, *gyro)


def imu_state_variables() -> tuple[Variable, ...]:
    """The noise states (6 samples, then the step counter), all starting at 0."""
    return tuple(Variable(name, "1", 0.0, "IMU noise state (written by the FMU)")
                 for name in IMU_NOISE_STATE_NAMES)
