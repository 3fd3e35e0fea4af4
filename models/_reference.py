"""Reference solutions of the linear double-integrator network (oracles for co-simulation).

Per axis ``d`` in (x, y, z), independently:

    p'' = u,   u = sigma (C x_c + D xi),   x_c' = A x_c + B xi,
    xi = L_f (p - h(t)) + L_tau r(t),      x_c(t0) = 0,

with one SISO controller ``(A, B, C, D)`` per agent and axis.  The state
``Z = (p, v, x_c)`` (agent-major controller states) obeys ``Z' = M Z + F w(t)`` with
``w = -L_f h + L_tau r``; the three axes are the three columns of ``Z``.

* :func:`continuous_reference`: tight DOP853 integration restarted at breakpoints;
* :func:`sampled_reference`: the exact discrete-time model of a co-simulation master
  with communication step ``h`` (``xi_k`` from ``p(t_k)``, ``u_k`` through the
  controller's direct feedthrough, everything held over ``[t_k, t_k + h)``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from ._tf import StateSpace, discretise_zoh

__all__ = ["ReferenceInputError", "ReferenceSolution", "continuous_reference", "sampled_reference"]

FloatArray = NDArray[np.float64]
Signal = Callable[[float], ArrayLike]


class ReferenceInputError(ValueError):
    """Inconsistent inputs to a reference solution."""


@dataclass(frozen=True, slots=True, eq=False)
class ReferenceSolution:
    """Sampled trajectories: ``t (n,)`` [s]; ``y``, ``v``, ``xi``, ``u`` ``(n, m, 3)``.

    ``y`` positions [m], ``v`` velocities [m/s], ``xi`` tracking signals [m],
    ``u`` acceleration commands [m/s^2] (for the sampled solution: the value held on
    ``[t_k, t_k + h)``); ``xc (n, m, n_c, 3)`` controller states.
    """

    t: FloatArray
    y: FloatArray
    v: FloatArray
    xi: FloatArray
    u: FloatArray
    xc: FloatArray


@dataclass(frozen=True, slots=True, eq=False)
class _Network:
    m: int
    nc: int
    L_f: FloatArray
    L_tau: FloatArray
    M: FloatArray
    F: FloatArray
    out_u: FloatArray
    sigma_d: float


def _dense(name: str, L: Any, shape0: int | None = None) -> FloatArray:
    arr = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=float)
    if arr.ndim != 2 or (shape0 is not None and arr.shape[0] != shape0):
        raise ReferenceInputError(f"'{name}' has shape {arr.shape}")
    return np.asarray(arr, dtype=float)


def _network(L_f: Any, L_tau: Any, controller: StateSpace, sigma: float) -> _Network:
    if not controller.is_siso:
        raise ReferenceInputError("'controller' must be SISO (one per agent and axis)")
    if not (np.isfinite(sigma) and sigma > 0):
        raise ReferenceInputError(f"'sigma' must be > 0 (got {sigma})")
    Lf = _dense("L_f", L_f)
    m = Lf.shape[0]
    if Lf.shape != (m, m):
        raise ReferenceInputError(f"'L_f' must be square (got {Lf.shape})")
    Lt = _dense("L_tau", L_tau, m)
    A, B, C, D = controller.A, controller.B, controller.C, float(controller.D[0, 0])
    nc = controller.n_states
    eye = np.eye(m)
    n_tot = 2 * m + m * nc
    M = np.zeros((n_tot, n_tot))
    M[:m, m:2 * m] = eye
    M[m:2 * m, :m] = sigma * D * Lf
    M[m:2 * m, 2 * m:] = sigma * np.kron(eye, C)
    M[2 * m:, :m] = np.kron(Lf, B)
    M[2 * m:, 2 * m:] = np.kron(eye, A)
    F = np.zeros((n_tot, m))
    F[m:2 * m] = sigma * D * eye
    F[2 * m:] = np.kron(eye, B)
    out_u = sigma * np.kron(eye, C)
    return _Network(m, nc, Lf, Lt, M, F, out_u, sigma * D)


def _initial_state(net: _Network, p0: ArrayLike, v0: ArrayLike,
                   xc0: ArrayLike | None) -> FloatArray:
    p0a, v0a = np.asarray(p0, dtype=float), np.asarray(v0, dtype=float)
    for name, arr in (("p0", p0a), ("v0", v0a)):
        if arr.shape != (net.m, 3):
            raise ReferenceInputError(f"'{name}' must have shape ({net.m}, 3) (got {arr.shape})")
    xc = np.zeros((net.m, net.nc, 3)) if xc0 is None else np.asarray(xc0, dtype=float)
    if xc.shape != (net.m, net.nc, 3):
        raise ReferenceInputError(f"'xc0' must have shape ({net.m}, {net.nc}, 3) "
                                  f"(got {xc.shape})")
    return np.vstack([p0a, v0a, xc.reshape(net.m * net.nc, 3)])


def _w(net: _Network, formation: Signal, targets: Signal, t: float) -> FloatArray:
    """``-L_f h(t) + L_tau r(t)``, shape (m, 3)."""
    h = np.asarray(formation(t), dtype=float)
    r = np.asarray(targets(t), dtype=float)
    return -net.L_f @ h + net.L_tau @ r


def _outputs(net: _Network, t: FloatArray, Z: FloatArray, W: FloatArray) -> ReferenceSolution:
    """``Z (n, N, 3)``, ``W (n, m, 3)`` -> solution record."""
    m = net.m
    p, v, xc = Z[:, :m], Z[:, m:2 * m], Z[:, 2 * m:]
    xi = np.einsum("ij,njd->nid", net.L_f, p) + W
    u = net.sigma_d * xi + np.einsum("ij,njd->nid", net.out_u, xc)
    xc_out = xc.reshape(len(t), m, net.nc, 3).copy()
    return ReferenceSolution(np.asarray(t, dtype=float), p.copy(), v.copy(), xi, u, xc_out)


def continuous_reference(*, L_f: Any, L_tau: Any, controller: StateSpace, sigma: float,
                         p0: ArrayLike, v0: ArrayLike, formation: Signal, targets: Signal,
                         times: ArrayLike, breakpoints: Sequence[float] = (),
                         xc0: ArrayLike | None = None, rtol: float = 1e-11,
                         atol: float = 1e-12) -> ReferenceSolution:
    """Continuous-time solution sampled at ``times`` (n,) [s], starting at ``times[0]``.

    ``L_f (m, m)``, ``L_tau (m, tau)`` dense or sparse; ``p0``, ``v0`` ``(m, 3)`` at
    ``times[0]``; ``formation(t) -> (m, 3)`` offsets h [m], ``targets(t) -> (tau, 3)``
    positions r [m].  ``breakpoints`` are times where ``h`` or ``r`` is not smooth
    (e.g. a target starting to move): the DOP853 integration (``rtol``, ``atol``) is
    restarted there so the error stays at the solver tolerance.  ``xc0 (m, n_c, 3)``:
    initial controller states (default zeros, so ``u(t0) = sigma D xi(t0)``).
    """
    net = _network(L_f, L_tau, controller, sigma)
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.size == 0 or np.any(np.diff(t) <= 0):
        raise ReferenceInputError("'times' must be a non-empty strictly increasing 1-D array")
    Z = _initial_state(net, p0, v0, xc0)
    cuts = [t[0], *sorted(b for b in set(breakpoints) if t[0] < b < t[-1]), t[-1]]
    n_state = Z.shape[0]

    def rhs(time: float, z: FloatArray) -> FloatArray:
        Zt = z.reshape(n_state, 3)
        return (net.M @ Zt + net.F @ _w(net, formation, targets, time)).ravel()

    from scipy.integrate import solve_ivp  # here, not at import (≈ 0.2 s)

    samples = np.empty((t.size, n_state, 3))
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        last = k == len(cuts) - 2
        mask = (t >= a) & ((t <= b) if last else (t < b))
        t_eval = np.unique(np.concatenate([t[mask], [b]]))
        if a == b:
            continue
        sol = solve_ivp(rhs, (a, b), Z.ravel(), method="DOP853", t_eval=t_eval,
                        rtol=rtol, atol=atol)
        if not sol.success:
            raise RuntimeError(f"DOP853 failed on [{a}, {b}]: {sol.message}")
        Y = sol.y.T.reshape(-1, n_state, 3)
        keep = np.isin(t_eval, t[mask])
        samples[mask] = Y[keep]
        Z = Y[-1]
    if t.size == 1:
        samples[0] = Z
    W = np.stack([_w(net, formation, targets, float(tk)) for tk in t])
    return _outputs(net, t, samples, W)


def sampled_reference(*, L_f: Any, L_tau: Any, controller: StateSpace, sigma: float,
                      p0: ArrayLike, v0: ArrayLike, formation: Signal, targets: Signal,
                      step: float, n_steps: int, t0: float = 0.0,
                      xc0: ArrayLike | None = None) -> ReferenceSolution:
    """Exact sampled-data solution at ``t_k = t0 + k step``, ``k = 0..n_steps``.

    At each ``t_k``: ``xi_k = L_f (p(t_k) - h(t_k)) + L_tau r(t_k)``,
    ``u_k = sigma (C x_c,k + D xi_k)``; then ``u_k`` is held on ``[t_k, t_k + step)``
    (double integrator advanced exactly) and ``x_c`` is advanced exactly with ``xi_k``
    held (:func:`discretise_zoh`).  This is what a co-simulation master computes when it
    reads ``y``, forms ``xi``, feeds the controller FMU (direct feedthrough), feeds
    ``u`` to the plant and steps every FMU by ``step``.  ``xc0`` as in
    :func:`continuous_reference`.
    """
    net = _network(L_f, L_tau, controller, sigma)
    if not (np.isfinite(step) and step > 0):
        raise ReferenceInputError(f"'step' must be > 0 (got {step})")
    if n_steps < 0:
        raise ReferenceInputError(f"'n_steps' must be >= 0 (got {n_steps})")
    Phi, Gam = _sampled_matrices(net, controller, sigma, step)
    Z = _initial_state(net, p0, v0, xc0)
    t = t0 + step * np.arange(n_steps + 1)
    Zs = np.empty((n_steps + 1, *Z.shape))
    Ws = np.empty((n_steps + 1, net.m, 3))
    for k in range(n_steps + 1):
        Ws[k] = _w(net, formation, targets, float(t[k]))
        Zs[k] = Z
        Z = Phi @ Z + Gam @ Ws[k]
    return _outputs(net, t, Zs, Ws)


def _sampled_matrices(net: _Network, controller: StateSpace, sigma: float,
                      step: float) -> tuple[FloatArray, FloatArray]:
    """``Z_{k+1} = Phi Z_k + Gam w_k`` for one communication step."""
    m, h = net.m, step
    Ad, Bd = discretise_zoh(controller, step)
    eye = np.eye(m)
    n_tot = net.M.shape[0]
    # u_k = U_z Z_k + U_w w_k ; xi_k = L_f p_k + w_k
    U_z = np.zeros((m, n_tot))
    U_z[:, :m] = net.sigma_d * net.L_f
    U_z[:, 2 * m:] = net.out_u
    U_w = net.sigma_d * eye
    Phi = np.zeros((n_tot, n_tot))
    Phi[:m, :m] = eye
    Phi[:m, m:2 * m] = h * eye
    Phi[m:2 * m, m:2 * m] = eye
    Phi[:m] += 0.5 * h * h * U_z
    Phi[m:2 * m] += h * U_z
    Phi[2 * m:, :m] = np.kron(net.L_f, Bd)
    Phi[2 * m:, 2 * m:] = np.kron(eye, Ad)
    Gam = np.zeros((n_tot, m))
    Gam[:m] = 0.5 * h * h * U_w
    Gam[m:2 * m] = h * U_w
    Gam[2 * m:] = np.kron(eye, Bd)
    return Phi, Gam
