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

import ctypes
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from niswarm.models import WIND_INPUTS

from ..master import NativeContext, NativeKernel, Signal
from ._memo import PointMemo

__all__ = ["DrydenTurbulence", "ShapingFilter", "WindField", "WindSource", "dryden_filter"]


class _WindState(ctypes.Structure):  # nsw_wind_state in c/stage_wind.c
    _fields_ = [("fns", ctypes.c_void_p), ("comps", ctypes.c_void_p), ("vrs", ctypes.c_void_p),
                ("size", ctypes.c_size_t), ("rows", ctypes.c_void_p)]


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

    def samples(self, count: int) -> NDArray[np.float64]:
        """The next ``count`` samples (count, m, 3) [m/s]: exactly ``count`` calls of
        :meth:`sample` (the generator's normals are one stream, drawn for the block at once
        in the order the calls would draw them)."""
        sizes = [self.m * f.A.shape[0] for f in self.filters if f is not None]
        z = self.rng.standard_normal(count * sum(sizes))
        out = np.empty((count, self.m, 3))
        at = 0
        for i in range(count):
            out[i] = self._next(z, at)
            at += sum(sizes)
        return out

    def _next(self, z: NDArray[np.float64], at: int) -> NDArray[np.float64]:
        local = np.zeros((self.m, 3))
        for j, f in enumerate(self.filters):
            if f is None:
                continue
            n = f.A.shape[0]
            w = z[at:at + self.m * n].reshape(self.m, n)
            at += self.m * n
            x = self._states[j]
            if x is None:
                x = w @ np.linalg.cholesky(f.P).T
            else:
                x = x @ f.Phi.T + w @ self._chol[j].T
            self._states[j] = x
            local[:, j] = (x @ f.C.T)[:, 0]
        return local @ self.axes.T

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

    The samples of point k are made once, in point order, whichever path asks first
    (:meth:`rows`); the C kernel (``c/stage_wind.c``) writes them to the plants.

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
        self.m = m
        self._memo = PointMemo(self._sample)

    def _sample(self, k0: int, count: int) -> tuple[NDArray[np.float64]]:
        if self.turbulence is None:
            return (np.tile(self.mean, (count, self.m, 1)),)
        return (self.mean + self.turbulence.samples(count),)

    def rows(self, k0: int, count: int) -> NDArray[np.float64]:
        """(count, m, 3) C-contiguous: the wind [m/s, ENU] of points ``k0 .. k0 + count - 1``
        (the turbulence sampled once per point, in point order; points before ``k0`` are
        forgotten).

        Raises:
            ValueError: ``k0`` is before a point already forgotten.
        """
        return self._memo.rows(k0, count)[0]

    def plant_inputs(self, k: int) -> NDArray[np.float64]:
        """The stage: the plants' ``wind.x/y/z`` at point ``k`` (:meth:`velocity`)."""
        return self.velocity(k)

    def velocity(self, k: int) -> NDArray[np.float64]:
        """(m, 3) air velocity at every agent at point k [m/s] (asking twice for the same k
        gives the same values; a point before the last one asked for is refused).

        Raises:
            ValueError: for a point before the last one asked for.
        """
        return self.rows(k, 1)[0]

    def native(self, context: NativeContext) -> NativeKernel | None:
        """This wind as a C kernel writing the plants' wind inputs (None for a subclass)."""
        fn = context.kernel("nsw_stage_wind")
        if type(self) is not WindField or fn is None:
            return None
        ports = context.plant_ports(self.inputs, write=True)
        state, held = _WindState(ports.fns, ports.comps, ports.vrs, ports.size), []

        def prepare(k0: int, count: int) -> None:
            rows = self.rows(k0, count)
            state.rows = rows.ctypes.data
            held[:] = [rows]

        return NativeKernel(fn, ctypes.addressof(state), prepare=prepare, keep=(state, ports, held))
