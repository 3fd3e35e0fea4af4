"""Wind at every agent: a constant mean plus seeded Dryden turbulence.

The wind is the air velocity at each vehicle [m/s, ENU]; the master writes it to the
plants' ``wind.x/y/z`` inputs at every communication point (held over the step), and the
plant turns it into a force through its drag, ``-m D (v - wind)`` (continuous inside the
FMU: the force follows the vehicle's own velocity within the step).

Turbulence (Dryden form, MIL-F-8785C / MIL-HDBK-1797, frozen turbulence carried past
the vehicle at the mean wind speed V): along the mean wind (u), across it (v) and
vertically (w), with time constants T = L / V,

    H_u(s) = K_u / (1 + T_u s),   H_v,w(s) = K (1 + sqrt(3) T s) / (1 + T s)^2,

each gain K set so the stationary standard deviation is exactly ``sigma``.  Every agent
has its own independent realisation.  The filters are discretised exactly at the
communication step (Van Loan), so the samples have the Dryden autocorrelation
``R_u(tau) = sigma^2 exp(-tau/T)``, ``R_v,w(tau) = sigma^2 (1 - tau/(2T)) exp(-tau/T)``
at every lag, and start stationary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from niswarm.models import WIND_INPUTS

from ..master import Signal

__all__ = ["DrydenTurbulence", "ShapingFilter", "WindField", "WindSource", "dryden_filter"]


class WindSource(Protocol):
    """The air velocity at every agent (written to the plants' ``wind.x/y/z`` inputs)."""

    def velocity(self, k: int) -> NDArray[np.float64]:
        """(m, 3) wind at communication point ``k`` [m/s, ENU], held over the step."""
        ...


@dataclass(frozen=True, slots=True, eq=False)
class ShapingFilter:
    """One turbulence component: x' = A x + B w (unit white noise), out = C x; and its
    exact discretisation over ``step``: x_{k+1} = Phi x_k + q_k, q_k ~ N(0, Q).

    Attributes: A (n, n) [1/s]; B (n, 1); C (1, n) [m/s]; step [s]; Phi (n, n);
    Q (n, n); P (n, n) the stationary state covariance (of both forms).
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    step: float
    Phi: NDArray[np.float64]
    Q: NDArray[np.float64]
    P: NDArray[np.float64]

    def autocovariance(self, lag: int) -> float:
        """Covariance of the output samples ``lag`` steps apart [m²/s²]."""
        return float((self.C @ np.linalg.matrix_power(self.Phi, lag) @ self.P @ self.C.T)[0, 0])


def dryden_filter(*, sigma: float, time_constant: float, step: float,
                  first_order: bool) -> ShapingFilter:
    """The exact sampled Dryden filter of one component.

    Args:
        sigma: stationary standard deviation [m/s], > 0.
        time_constant: T = L / V [s], > 0.
        step: sampling period [s], > 0.
        first_order: the along-wind form 1/(1 + T s) (else (1 + sqrt(3) T s)/(1 + T s)^2).

    Raises:
        ValueError: when a value is not > 0.
    """
    for name, value in (("sigma", sigma), ("time_constant", time_constant), ("step", step)):
        if not value > 0:
            raise ValueError(f"'{name}' must be > 0 (got {value})")
    T = time_constant
    if first_order:
        A, B, C = np.array([[-1.0 / T]]), np.array([[1.0]]), np.array([[1.0]])
    else:  # (sqrt(3) T s + 1) / (T s + 1)^2, controllable canonical form
        A = np.array([[0.0, 1.0], [-1.0 / T**2, -2.0 / T]])
        B = np.array([[0.0], [1.0]])
        C = np.array([[1.0 / T**2, np.sqrt(3.0) / T]])
    P1 = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    gain = sigma / np.sqrt((C @ P1 @ C.T)[0, 0])
    B, P = B * gain, P1 * gain**2
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    F = scipy.linalg.expm(M * step)
    Phi = F[n:, n:].T
    Q = Phi @ F[:n, n:]
    return ShapingFilter(A, B, C, step, Phi, (Q + Q.T) / 2, P)


class DrydenTurbulence:
    """Independent Dryden turbulence at m agents, one sample per communication step.

    Args:
        sigma: (along, cross, vertical) standard deviations [m/s], each >= 0 (0: none).
        length_scale: (L_u, L_v, L_w) [m], > 0.
        mean: the mean wind (ENU) [m/s]; its horizontal part sets the along-wind axis
            and the speed V carrying the turbulence (must be > 0).
        step: the communication step [s]; m: number of agents.
        rng: the seeded generator of the wind stream.

    Raises:
        ValueError: when the mean wind has no horizontal part, or on a bad value.
    """

    def __init__(self, *, sigma: tuple[float, float, float],
                 length_scale: tuple[float, float, float], mean: tuple[float, float, float],
                 step: float, m: int, rng: np.random.Generator) -> None:
        speed = float(np.hypot(mean[0], mean[1]))
        if not speed > 0:
            raise ValueError(f"the mean wind needs a horizontal part to carry turbulence (got {mean})")
        along = np.array([mean[0], mean[1], 0.0]) / speed
        self.axes = np.column_stack([along, np.cross([0.0, 0.0, 1.0], along), [0.0, 0.0, 1.0]])
        self.filters = tuple(
            dryden_filter(sigma=s, time_constant=L / speed, step=step, first_order=j == 0)
            if s > 0 else None
            for j, (s, L) in enumerate(zip(sigma, length_scale)))
        self.m, self.rng = m, rng
        self._states: list[NDArray[np.float64] | None] = [None, None, None]
        self._chol = tuple(np.linalg.cholesky(f.Q) if f else None for f in self.filters)

    def sample(self) -> NDArray[np.float64]:
        """The next (m, 3) gust velocities, ENU [m/s] (the first call: a stationary draw)."""
        local = np.zeros((self.m, 3))
        for j, f in enumerate(self.filters):
            if f is None:
                continue
            x = self._states[j]
            n = f.A.shape[0]
            if x is None:
                x = self.rng.standard_normal((self.m, n)) @ np.linalg.cholesky(f.P).T
            else:
                x = x @ f.Phi.T + self.rng.standard_normal((self.m, n)) @ self._chol[j].T
            self._states[j] = x
            local[:, j] = (x @ f.C.T)[:, 0]
        return local @ self.axes.T


class WindField:
    """The wind at every agent at communication point k: mean plus turbulence.

    Args:
        mean: constant wind (ENU) [m/s].
        turbulence: gusts added on top (None: the mean alone).
        m: number of agents.
    """

    signal = Signal.PLANT_INPUTS
    inputs = WIND_INPUTS

    def __init__(self, *, mean: tuple[float, float, float],
                 turbulence: DrydenTurbulence | None, m: int) -> None:
        self.mean = np.asarray(mean, dtype=float)
        self.turbulence = turbulence
        self._k: int | None = None
        self._out = np.tile(self.mean, (m, 1))

    def plant_inputs(self, k: int) -> NDArray[np.float64]:
        """The stage: the plants' ``wind.x/y/z`` at point ``k`` (:meth:`velocity`)."""
        return self.velocity(k)

    def velocity(self, k: int) -> NDArray[np.float64]:
        """(m, 3) air velocity at every agent at point k [m/s]; points must come in order
        (asking twice for the same k gives the same values)."""
        if self.turbulence is not None and k != self._k:
            if self._k is not None and k != self._k + 1:
                raise ValueError(f"wind asked for point {k} after point {self._k}: points come in order")
            self._out = self.mean + self.turbulence.sample()
        self._k = k
        return self._out
