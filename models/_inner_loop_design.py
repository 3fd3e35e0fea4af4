"""Design figures of the inner loop from its linearisation about hover.

About hover, with the motor lag and the geometric PD controller, each axis is linear:

* roll/pitch (and so horizontal acceleration, ``a_h ≈ g θ`` with ``θ_d = a_cmd/g``):
  ``G_xy(s) = kp / (τ s³ + s² + kd s + kp)``;
* vertical acceleration: ``G_z(s) = 1 / (τ s + 1)`` (the collective thrust is a
  feed-forward through the motor lag);
* yaw angle: ``G_ψ(s) = kp_ψ / (τ s³ + s² + kd_ψ s + kp_ψ)``.

:func:`inner_loop_figures` returns their -3 dB bandwidths, 90 % rise times and poles;
:func:`design_inner_loop_gains` gives the default pole placement for another motor lag.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ._quad_params import QuadcopterParams

__all__ = [
    "AxisFigures",
    "InnerLoopFigures",
    "InnerLoopGains",
    "design_inner_loop_gains",
    "inner_loop_figures",
]


@dataclass(frozen=True, slots=True)
class AxisFigures:
    """One axis of the linearised inner loop."""

    bandwidth: float  # rad/s, where |G(jω)| = 1/sqrt(2)
    rise_time_90: float  # s, first time the unit-step response reaches 0.9
    poles: tuple[complex, ...]  # rad/s, closed-loop poles
    num: tuple[float, ...]  # transfer function, highest power first
    den: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class InnerLoopFigures:
    """Horizontal acceleration, vertical acceleration and yaw axes."""

    horizontal: AxisFigures
    vertical: AxisFigures
    yaw: AxisFigures


@dataclass(frozen=True, slots=True)
class InnerLoopGains:
    """Attitude gains; ``as_overrides()`` feeds :meth:`QuadcopterParams.with_overrides`."""

    att_kp: float  # 1/s2
    att_kd: float  # 1/s
    yaw_kp: float  # 1/s2
    yaw_kd: float  # 1/s

    def as_overrides(self) -> dict[str, float]:
        """``{"att_kp": ..., "att_kd": ..., "yaw_kp": ..., "yaw_kd": ...}``."""
        return {"att_kp": self.att_kp, "att_kd": self.att_kd,
                "yaw_kp": self.yaw_kp, "yaw_kd": self.yaw_kd}


def design_inner_loop_gains(motor_tau: float, *, yaw_pole: float = 10.0) -> InnerLoopGains:
    """Default pole placement for motor lag ``motor_tau`` [s].

    Roll/pitch: triple pole at ``p = 1/(3 τ)`` (the fastest real triple pole the
    structure allows: the pole sum is fixed at 1/τ).  Yaw: double pole at
    ``yaw_pole`` [rad/s], the third at ``1/τ - 2 yaw_pole``.
    """
    if not motor_tau > 0.0:
        raise ValueError(f"'motor_tau' must be > 0 (got {motor_tau!r})")
    if not 0.0 < yaw_pole < 1.0 / (3.0 * motor_tau):
        raise ValueError(f"'yaw_pole' must be in (0, 1/(3 motor_tau)) = "
                         f"(0, {1.0 / (3.0 * motor_tau)!r}) rad/s (got {yaw_pole!r})")
    p = 1.0 / (3.0 * motor_tau)
    b = 1.0 / motor_tau - 2.0 * yaw_pole
    return InnerLoopGains(att_kp=p * p / 3.0, att_kd=p,
                          yaw_kp=motor_tau * yaw_pole**2 * b,
                          yaw_kd=motor_tau * (yaw_pole**2 + 2.0 * yaw_pole * b))


def _step_response(num: list[float], den: list[float]) -> Callable[[float], float]:
    """Exact unit-step response ``y(t) = C A⁻¹ (e^{At} - I) B`` (no pole at 0)."""
    from scipy import signal  # here, not at import: scipy.signal costs ≈ 0.5 s to import

    a, b, c, d = signal.tf2ss(num, den)
    a_inv_b = np.linalg.solve(a, b)

    def y(t: float) -> float:
        return float((c @ (expm(a * t) @ a_inv_b - a_inv_b))[0, 0] + d[0, 0])

    return y


def _axis(num: list[float], den: list[float]) -> AxisFigures:
    from scipy import optimize  # here, not at import (≈ 0.2 s)

    poles = np.roots(den)
    slowest, fastest = min(abs(poles)), max(abs(poles))
    y = _step_response(num, den)
    # Bracket the first 90 % crossing on a grid finer than the fastest time constant.
    dt = 0.05 / fastest
    t_lo = 0.0
    while y(t_lo + dt) < 0.9:
        t_lo += dt
        if t_lo > 100.0 / slowest:
            raise ValueError(f"step response of {num}/{den} never reaches 90 %")
    t90 = optimize.brentq(lambda t: y(t) - 0.9, t_lo, t_lo + dt, xtol=1e-14)

    def gain_minus_half(w: float) -> float:
        return abs(np.polyval(num, 1j * w) / np.polyval(den, 1j * w)) ** 2 - 0.5

    bw = optimize.brentq(gain_minus_half, 1e-6 * slowest, 1e3 * fastest, xtol=1e-12)
    return AxisFigures(bandwidth=float(bw), rise_time_90=float(t90),
                       poles=tuple(complex(s) for s in sorted(poles, key=abs)),
                       num=tuple(num), den=tuple(den))


def inner_loop_figures(params: QuadcopterParams | None = None) -> InnerLoopFigures:
    """Bandwidths, rise times and poles of the linearised inner loop of ``params``."""
    p = QuadcopterParams() if params is None else params
    tau = p.motor_tau
    return InnerLoopFigures(
        horizontal=_axis([p.att_kp], [tau, 1.0, p.att_kd, p.att_kp]),
        vertical=_axis([1.0], [tau, 1.0]),
        yaw=_axis([p.yaw_kp], [tau, 1.0, p.yaw_kd, p.yaw_kp]),
    )
