"""Design figures of the inner loop from its linearisation about hover.

About hover, with the motor lag ``τ`` and the cascade attitude P (``k_a``) -> rate PD
(``k_w``, rate-derivative ``k_d`` on the angular acceleration), each axis is linear:

* roll/pitch (and so horizontal acceleration, ``a_h ≈ g θ`` with ``θ_d = a_cmd/g``):
  ``G_xy(s) = k_w k_a / (τ s³ + (1 + k_d) s² + k_w s + k_w k_a)``.  Derivation: the
  torque lags its command, ``(τ s + 1) J s² θ = J (k_w (k_a (θ_d - θ) - s θ) - k_d s² θ)``;
  the ``k_d`` term raises the pole sum from ``1/τ`` to ``(1 + k_d)/τ``.
* vertical acceleration: ``G_z(s) = 1 / (τ s + 1)`` (the collective thrust is a
  feed-forward through the motor lag);
* yaw angle: ``G_ψ(s)``, the same form with the yaw gains.

:func:`inner_loop_figures` returns their -3 dB bandwidths, 90 % rise times and poles;
:func:`design_inner_loop_gains` gives the default pole placement (all three poles of an
axis at one real ``-p``) for any motor lag.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ._quad_params import ATTITUDE_POLE, YAW_POLE, QuadcopterParams, triple_pole_gains

__all__ = [
    "AxisFigures",
    "InnerLoopFigures",
    "InnerLoopGains",
    "design_inner_loop_gains",
    "inner_loop_figures",
    "inner_loop_polynomials",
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
    """Cascade gains; ``as_overrides()`` feeds :meth:`QuadcopterParams.with_overrides`."""

    att_p: float  # 1/s, rate set-point per rad
    att_rate_p: float  # 1/s
    att_rate_d: float  # 1
    yaw_p: float  # 1/s
    yaw_rate_p: float  # 1/s
    yaw_rate_d: float  # 1

    def as_overrides(self) -> dict[str, float]:
        """``{"att_p": ..., "att_rate_p": ..., ..., "yaw_rate_d": ...}``."""
        return {"att_p": self.att_p, "att_rate_p": self.att_rate_p,
                "att_rate_d": self.att_rate_d, "yaw_p": self.yaw_p,
                "yaw_rate_p": self.yaw_rate_p, "yaw_rate_d": self.yaw_rate_d}


def design_inner_loop_gains(motor_tau: float, *, attitude_pole: float = ATTITUDE_POLE,
                            yaw_pole: float = YAW_POLE) -> InnerLoopGains:
    """Triple-pole placement for motor lag ``motor_tau`` [s].

    Roll/pitch: all three roots of ``τ s³ + (1 + k_d) s² + k_w s + k_w k_a`` at
    ``-attitude_pole`` [rad/s] (``k_d = 3 τ p - 1``, ``k_w = 3 τ p²``, ``k_a = p/3``);
    yaw likewise at ``-yaw_pole``.  Any ``p > 0`` is reachable: the rate loop's D term
    (angular-acceleration feedback) sets the pole sum.

    Raises:
        ValueError: when ``motor_tau``, ``attitude_pole`` or ``yaw_pole`` is not > 0.
    """
    for name, value in (("motor_tau", motor_tau), ("attitude_pole", attitude_pole),
                        ("yaw_pole", yaw_pole)):
        if not (np.isfinite(value) and value > 0.0):
            raise ValueError(f"{name!r} must be > 0 (got {value!r})")
    att = triple_pole_gains(motor_tau, attitude_pole)
    yaw = triple_pole_gains(motor_tau, yaw_pole)
    return InnerLoopGains(att_p=att[0], att_rate_p=att[1], att_rate_d=att[2],
                          yaw_p=yaw[0], yaw_rate_p=yaw[1], yaw_rate_d=yaw[2])


def attitude_polynomial(motor_tau: float, k_att: float, k_rate: float,
                        k_rate_d: float) -> list[float]:
    """``[τ, 1 + k_d, k_w, k_w k_a]``: the closed attitude loop's denominator about hover."""
    return [motor_tau, 1.0 + k_rate_d, k_rate, k_rate * k_att]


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


def inner_loop_polynomials(params: QuadcopterParams | None = None,
                           ) -> dict[str, tuple[list[float], list[float]]]:
    """``{"horizontal" | "vertical" | "yaw": (num, den)}``: the linearised closed inner loop of
    ``params`` per axis (``a / a_cmd`` for the translations, ``psi / psi_cmd`` for yaw), as
    polynomial coefficients in s, highest power first.  Cheap: no scipy import."""
    p = QuadcopterParams() if params is None else params
    tau = p.motor_tau
    return {
        "horizontal": ([p.att_rate_p * p.att_p],
                       attitude_polynomial(tau, p.att_p, p.att_rate_p, p.att_rate_d)),
        "vertical": ([1.0], [tau, 1.0]),
        "yaw": ([p.yaw_rate_p * p.yaw_p],
                attitude_polynomial(tau, p.yaw_p, p.yaw_rate_p, p.yaw_rate_d)),
    }


def inner_loop_figures(params: QuadcopterParams | None = None) -> InnerLoopFigures:
    """Bandwidths, rise times and poles of the linearised inner loop of ``params``."""
    tfs = inner_loop_polynomials(params)
    return InnerLoopFigures(horizontal=_axis(*tfs["horizontal"]),
                            vertical=_axis(*tfs["vertical"]), yaw=_axis(*tfs["yaw"]))
