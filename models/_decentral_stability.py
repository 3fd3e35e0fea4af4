"""Stability of the decentralised sampled loop with a latency on every link.

In decentralised mode (the paper's Section V remark) agent i computes
``xi_i = L_f[i, i] p_i(t_k) + sum_{j != i} L_f[i, j] p_j(t_{k-d})``: its own position
without delay, its neighbours' as they arrive ``d`` communication steps late.  With
``D = diag(L_f)`` and ``O = L_f - D`` that is ``xi_k = D p_k + O p_{k-d}``; D and O do not
commute in general, so unlike the base station's latency (``xi_k = L_f p_{k-d}``, one
eigenvalue of L_f per mode: :func:`~niswarm.models.delayed_spectral_radius`) the loop does
not split into modes and is analysed whole, per axis, with state

    (p_k, v_k, x_c,k, p_{k-1}, ..., p_{k-d}),   size m (2 + n_c + d),

for double-integrator agents under ``u_k = sigma (C x_c,k + D_c xi_k)`` held over the step
(zero-order hold) and the controller discretised exactly (ZOH) at the step.  Latencies may
also differ per link (``xi_i = L_ii p_i,k + sum_j L_ij p_j,k-d_ij``; d the largest).
With an ``agent`` model ``P(s) = p / u`` (e.g. a quadcopter axis, :func:`quadcopter_agent`)
in place of the double integrator the state is ``(x_agent, x_c, p_{k-1}, ..., p_{k-d})``
agent by agent, the agent discretised exactly too (:func:`agent_loop_matrix`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._agent_loop import agent_state_space
from ._cf_agent import DiscreteAgent
from ._stability import CertificateError, positive, siso_state_space
from ._tf import StateSpace, TransferFunction, discretise_zoh

__all__ = ["decentralised_loop_matrix", "decentralised_spectral_radius",
           "largest_stable_link_latency", "agent_loop_matrix"]


def _latency_matrix(delay_steps: int | ArrayLike, m: int) -> NDArray[np.intp]:
    """(m, m) latency of every link j -> i at [i, j] (0 on the diagonal: the own position)."""
    d = np.asarray(delay_steps)
    if d.ndim == 0:
        d = np.full((m, m), int(d))
    if d.shape != (m, m) or not np.issubdtype(d.dtype, np.integer):
        raise CertificateError(f"'delay_steps' must be an integer or an (m, m) integer array "
                               f"(got {d.dtype} of shape {d.shape})")
    if np.any(d < 0):
        raise CertificateError(f"'delay_steps' must be >= 0 (got {int(d.min())})")
    d = d.astype(np.intp).copy()
    np.fill_diagonal(d, 0)
    return d


def _checked_loop(controller: TransferFunction | StateSpace, sigma: float, L_f: ArrayLike, step: float,
                  delay_steps: int | ArrayLike
                  ) -> tuple[NDArray[np.float64], NDArray[np.intp], StateSpace, NDArray[Any], NDArray[Any]]:
    """The arguments of a loop matrix checked: ``L_f`` dense (m, m), every link's latency
    (m, m), N(s) as a SISO state space and its ZOH discretisation (Ad, Bd) at ``step``.

    Raises:
        CertificateError: ``sigma`` or ``step`` not > 0, a non-square ``L_f``, a negative
            latency or a non-SISO controller.
    """
    positive("sigma", sigma)
    positive("step", step)
    L = np.asarray(L_f.toarray() if hasattr(L_f, "toarray") else L_f, dtype=float)
    if L.ndim != 2 or L.shape[0] != L.shape[1]:
        raise CertificateError(f"'L_f' must be square (got shape {L.shape})")
    lat = _latency_matrix(delay_steps, L.shape[0])
    ss = siso_state_space(controller)
    Ad, Bd = discretise_zoh(ss, step)
    return L, lat, ss, Ad, Bd


def decentralised_loop_matrix(controller: TransferFunction | StateSpace, *, sigma: float,
                              L_f: ArrayLike, step: float,
                              delay_steps: int | ArrayLike) -> NDArray[np.float64]:
    """The one-step matrix of the decentralised sampled loop (one axis).

    Args:
        controller: N(s), SISO.
        sigma: the gain sigma > 0.
        L_f: (m, m) the formation Laplacian with pins (dense or sparse).
        step: the communication step h [s].
        delay_steps: every link's latency [communication steps] >= 0: one integer d for
            all, or an (m, m) integer array with the latency of link j -> i at [i, j] (its
            diagonal is ignored: an agent's own position is never late).

    Returns:
        (m (2 + n_c + d),) square matrix, d the largest latency: x_{k+1} = M x_k for
        x = (p, v, x_c agent by agent, p_{k-1}, ..., p_{k-d}).

    Raises:
        CertificateError: ``sigma`` or ``step`` not > 0, a negative latency, a non-SISO
            controller or a non-square ``L_f``.
    """
    L, lat, ss, Ad, Bd = _checked_loop(controller, sigma, L_f, step, delay_steps)
    m = L.shape[0]
    nc, h, d = ss.n_states, step, int(lat.max(initial=0))
    eye = np.eye(m)
    C, Dc = np.asarray(ss.C, dtype=float)[0], float(np.asarray(ss.D).ravel()[0])
    first = (2 + nc) * m  # the columns of p_{k-1}; p_{k-j} at first + (j - 1) m
    size = first + m * d
    M = np.zeros((size, size))
    p, v, x = slice(0, m), slice(m, 2 * m), slice(2 * m, first)

    def columns(j: int) -> slice:  # the state block of p_{k-j}
        return p if j == 0 else slice(first + (j - 1) * m, first + j * m)

    # xi_k = sum_j (L masked to latency j) p_{k-j};  u_k = sigma (I (x) C) x_c + sigma D_c xi_k
    bd = np.kron(eye, np.asarray(Bd, dtype=float)[:, :1])  # (m n_c, m)
    for j in np.unique(lat[L != 0]) if np.any(L) else ():
        seen = np.where(lat == j, L, 0.0)
        M[p, columns(int(j))] += 0.5 * h * h * sigma * Dc * seen
        M[v, columns(int(j))] += h * sigma * Dc * seen
        M[x, columns(int(j))] += bd @ seen
    u_x = sigma * np.kron(eye, C[None, :])
    M[p, x] += 0.5 * h * h * u_x
    M[v, x] += h * u_x
    M[p, p] += eye
    M[p, v] += h * eye
    M[v, v] += eye
    M[x, x] = np.kron(eye, Ad)
    for j in range(1, d + 1):  # p_{k-j} <- p_{k-j+1}
        M[columns(j), columns(j - 1)] = eye
    return M


def _agent_zoh(agent: TransferFunction | StateSpace | DiscreteAgent, step: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(Phi, Gamma, C) of the agent over one step: a continuous model held over ``step``, or
    a model already sampled at it (the crazyflie's firmware loops)."""
    if isinstance(agent, DiscreteAgent):
        if not np.isclose(agent.step, step, rtol=1e-12, atol=0.0):
            raise CertificateError(f"the agent model is sampled at {agent.step:g} s, not at the "
                                   f"communication step {step:g} s")
        return (np.asarray(agent.Phi, dtype=float), np.asarray(agent.Gamma, dtype=float),
                np.asarray(agent.C, dtype=float))
    plant = agent_state_space(agent)
    Phi, Gam = discretise_zoh(plant, step)
    return np.asarray(Phi, dtype=float), np.asarray(Gam, dtype=float), np.asarray(plant.C, dtype=float)


def agent_loop_matrix(controller: TransferFunction | StateSpace,
                      agent: TransferFunction | StateSpace | DiscreteAgent, *,
                      sigma: float, L_f: ArrayLike, step: float,
                      delay_steps: int | ArrayLike) -> NDArray[np.float64]:
    """:func:`decentralised_loop_matrix` with the agent model ``agent`` (``p / u``, SISO,
    strictly proper, or a :class:`DiscreteAgent` sampled at ``step``) in place of the double
    integrator: state
    ``(x_agent, x_c agent by agent, p_{k-1}, ..., p_{k-d})``, size m (n_agent + n_c + d)."""
    L, lat, ss, Ad, Bd = _checked_loop(controller, sigma, L_f, step, delay_steps)
    m = L.shape[0]
    Phi, Gam, Cp = _agent_zoh(agent, step)
    na, nc, d = Phi.shape[0], ss.n_states, int(lat.max(initial=0))
    eye = np.eye(m)
    C, Dc = np.asarray(ss.C, dtype=float)[0], float(np.asarray(ss.D).ravel()[0])
    Ca = np.kron(eye, Cp[:1])  # p_k = Ca x_agent
    a, x = slice(0, m * na), slice(m * na, m * (na + nc))
    first = m * (na + nc)
    M = np.zeros((first + m * d, first + m * d))
    gam = np.kron(eye, np.asarray(Gam, dtype=float)[:, :1])  # (m n_a, m)
    bd = np.kron(eye, np.asarray(Bd, dtype=float)[:, :1])  # (m n_c, m)
    # xi_k as a row block over the state: sum_j (L masked to latency j) p_{k-j}
    xi = np.zeros((m, M.shape[0]))
    for j in np.unique(lat[L != 0]) if np.any(L) else ():
        seen = np.where(lat == j, L, 0.0)
        if j == 0:
            xi[:, a] += seen @ Ca
        else:
            xi[:, first + (j - 1) * m:first + j * m] += seen
    u = sigma * Dc * xi
    u[:, x] += sigma * np.kron(eye, C[None, :])
    M[a, :] = gam @ u
    M[a, a] += np.kron(eye, Phi)
    M[x, :] = bd @ xi
    M[x, x] += np.kron(eye, Ad)
    if d:
        M[first:first + m, a] = Ca  # p_{k-1} <- p_k
        for j in range(2, d + 1):  # p_{k-j} <- p_{k-j+1}
            M[first + (j - 1) * m:first + j * m, first + (j - 2) * m:first + (j - 1) * m] = eye
    return M


def decentralised_spectral_radius(controller: TransferFunction | StateSpace, *, sigma: float,
                                  L_f: ArrayLike, step: float,
                                  delay_steps: int | ArrayLike,
                                  agent: TransferFunction | StateSpace | None = None) -> float:
    """Spectral radius of :func:`decentralised_loop_matrix` (< 1: the sampled loop with
    these link latencies converges); with ``agent``, of :func:`agent_loop_matrix`."""
    if agent is None:
        M = decentralised_loop_matrix(controller, sigma=sigma, L_f=L_f, step=step,
                                      delay_steps=delay_steps)
    else:
        M = agent_loop_matrix(controller, agent, sigma=sigma, L_f=L_f, step=step, delay_steps=delay_steps)
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def largest_stable_link_latency(controller: TransferFunction | StateSpace, *, sigma: float,
                                L_f: Any, step: float, max_delay: int = 100,
                                agent: TransferFunction | StateSpace | None = None) -> int | None:
    """The largest uniform link latency [communication steps] at which the decentralised
    loop is stable, counting up from 0 to the first unstable latency; -1 when even no
    latency is unstable, None when every latency up to ``max_delay`` is stable.

    Cost: one dense eigenvalue problem of size m (2 + n_c + d) per latency d (for Exp 1,
    about 0.2 s at d = 100 and 7 s at d = 400)."""
    for delay in range(max_delay + 1):
        if decentralised_spectral_radius(controller, sigma=sigma, L_f=L_f, step=step,
                                         delay_steps=delay, agent=agent) >= 1.0:
            return delay - 1
    return None
