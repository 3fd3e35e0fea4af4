"""An estimator of each agent's position from noisy fixes and its acceleration command.

:class:`CommandKalmanFilter` is a linear Kalman filter per agent and axis on the
constant-velocity model driven by the known acceleration: state (p, v), over one
communication step h

    x_{k+1} = F x_k + G u_k + w_k,   F = [[1, h], [0, 1]],  G = (h²/2, h),
    w_k ~ N(0, Q),  Q = q [[h³/3, h²/2], [h²/2, h]]   (white acceleration of PSD q),
    z_k = p_k + n_k,  n_k ~ N(0, r),

with u_k the command held over the step (what the agent's inner loop was asked to do)
and q covering what the command does not say: the inner loop's lag, drag, wind.  It runs
at its steady state: the gain K = P⁻Hᵀ (H P⁻ Hᵀ + r)⁻¹ from the discrete algebraic
Riccati equation for P⁻ (the a-priori covariance), so the filter is time-invariant and
the loop around it stays linear (its a-posteriori error covariance is (I − K H) P⁻).
Why linear and why the command: the outer loop sees translation only, which is linear
in (p, v, a); the command is the acceleration the agent will have within the inner
loop's bandwidth, so it plays the part of an accelerometer.  It is not the IMU-fused
on-board filter of the Crazyflie (issue 10 item 2): no IMU is modelled yet.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from ..master import Measurement, Signal

__all__ = ["CommandKalmanFilter"]


class CommandKalmanFilter:
    """Steady-state Kalman filter of every agent's position (a manipulator).

    The first fix initialises p with zero velocity; then every point predicts with the
    command of the last step and corrects with the fix.

    Args:
        step: the communication step h [s], > 0.
        acceleration_psd: q [m²/s³], > 0.
        fix_std: std of one fix per axis [m], > 0 (r = fix_std²).

    Raises:
        ValueError: on a value that is not > 0.
    """

    signal = Signal.MEASURED

    def __init__(self, *, step: float, acceleration_psd: float, fix_std: float) -> None:
        for name, value in (("step", step), ("acceleration_psd", acceleration_psd),
                            ("fix_std", fix_std)):
            if not value > 0:
                raise ValueError(f"'{name}' must be > 0 (got {value})")
        h, q, r = step, acceleration_psd, fix_std**2
        self.F = np.array([[1.0, h], [0.0, 1.0]])
        self.G = np.array([0.5 * h * h, h])
        self.Q = q * np.array([[h**3 / 3.0, h**2 / 2.0], [h**2 / 2.0, h]])
        self.r = r
        H = np.array([[1.0, 0.0]])
        self.P_prior = scipy.linalg.solve_discrete_are(self.F.T, H.T, self.Q, np.array([[r]]))
        self.K = (self.P_prior @ H.T / (self.P_prior[0, 0] + r))[:, 0]
        self.P_post = (np.eye(2) - np.outer(self.K, [1.0, 0.0])) @ self.P_prior
        self._p = self._v = np.zeros((0, 3))

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        z = point.measured
        if not self._p.size:
            self._p, self._v = z.copy(), np.zeros_like(z)
            return self._p
        if point.command is None:
            raise ValueError("CommandKalmanFilter needs the command in the Measurement")
        u = point.command
        (f00, f01), (_, f11) = self.F
        p_pred = f00 * self._p + f01 * self._v + self.G[0] * u
        v_pred = f11 * self._v + self.G[1] * u
        innovation = z - p_pred
        self._p = p_pred + self.K[0] * innovation
        self._v = v_pred + self.K[1] * innovation
        return self._p
