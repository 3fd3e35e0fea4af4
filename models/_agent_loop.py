"""The formation loop of one Laplacian mode with a general linear agent model.

The certificate's default agent is the paper's double integrator ``p'' = u``
(:mod:`._stability`).  A real vehicle's inner loop adds dynamics: per axis the agent is a
SISO, strictly proper LTI system ``P(s) = p / u`` with a state-space realisation
``x' = A x + B u``, ``p = C x``.  For the quadcopter (:func:`quadcopter_agent`):

    P(s) = G(s) / (s (s + d)),

with ``G`` the closed inner loop ``a / a_cmd`` of the axis (:mod:`._inner_loop_design`)
and ``d`` the linear rotor drag of the axis [1/s].

Per eigenvalue ``lam`` of ``L_ii`` the continuous loop is ``u = sigma N(s) lam p``
(positive feedback); the sampled loop holds ``u_k = sigma (C_c x_c,k + D_c lam p_seen)``
over ``[t_k, t_k + h)`` with ``p_seen = p_{k - delay}``; the agent and ``N(s)`` (input held)
are discretised exactly (zero-order hold), so the mode matrix below is the exact
one-step map of the co-simulation's linearisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._inner_loop_design import inner_loop_polynomials
from ._quad_params import QuadcopterParams
from ._tf import LTIError, StateSpace, TransferFunction, discretise_zoh, realise

__all__ = ["AgentAxes", "agent_state_space", "quadcopter_agent", "agent_closed_loop_roots",
           "agent_mode_matrices", "agent_mode_matrix"]


@dataclass(frozen=True, slots=True)
class AgentAxes:
    """Per-axis agent models ``P(s) = p / u`` (state space, p = C x, D = 0)."""

    horizontal: StateSpace  # x and y (identical about hover)
    vertical: StateSpace  # z

    def items(self) -> tuple[tuple[str, StateSpace], ...]:
        """``(("horizontal", P_xy), ("vertical", P_z))``."""
        return (("horizontal", self.horizontal), ("vertical", self.vertical))


def _series_agent(inner: TransferFunction, drag: float) -> StateSpace:
    """``p / u = inner(s) / (s (s + drag))``: state ``(p, v, x_inner)``."""
    g = realise(inner)
    if abs(g.D[0, 0]) > 0.0:
        raise LTIError("the inner loop a/a_cmd must be strictly proper")
    n = g.n_states
    A = np.zeros((n + 2, n + 2))
    A[0, 1] = 1.0
    A[1, 1] = -drag
    A[1, 2:] = g.C[0]
    A[2:, 2:] = g.A
    B = np.zeros((n + 2, 1))
    B[2:, 0] = g.B[:, 0]
    C = np.zeros((1, n + 2))
    C[0, 0] = 1.0
    return StateSpace(A, B, C, np.zeros((1, 1)))


def quadcopter_agent(params: QuadcopterParams | None = None) -> AgentAxes:
    """The linearised quadcopter about hover as a formation agent, per axis.

    ``P_xy(s) = G_xy(s) / (s (s + drag_xy))`` and ``P_z(s) = G_z(s) / (s (s + drag_z))``
    with ``G`` the closed inner loop of :func:`inner_loop_polynomials` (checked against a
    linearisation of the CasADi model in the tests).
    """
    p = QuadcopterParams() if params is None else params
    tfs = inner_loop_polynomials(p)
    return AgentAxes(horizontal=_series_agent(TransferFunction(*tfs["horizontal"]), p.drag_xy),
                     vertical=_series_agent(TransferFunction(*tfs["vertical"]), p.drag_z))


def agent_state_space(agent: TransferFunction | StateSpace) -> StateSpace:
    """A SISO, strictly proper agent ``p / u`` as a state space (D = 0 required)."""
    ss = realise(agent) if isinstance(agent, TransferFunction) else agent
    if not ss.is_siso:
        raise LTIError(f"the agent model must be SISO (one axis); got {ss.n_outputs} "
                       f"outputs x {ss.n_inputs} inputs")
    if ss.D[0, 0] != 0.0:
        raise LTIError("the agent model p/u must be strictly proper (D = 0)")
    return ss


def _dtype(lam: complex) -> type:
    return complex if np.imag(lam) != 0 else float


def _scalar(lam: complex) -> float | complex:
    """A mode's eigenvalue as a Python float when it is real (eigvals of a non-symmetric
    L_f gives complex128 with a zero imaginary part), else as a complex: the mode matrix
    is real exactly when the eigenvalue is, and numpy never casts a complex into it."""
    return complex(lam) if np.imag(lam) != 0 else float(np.real(lam))


def agent_closed_loop_roots(agent: StateSpace, controller: StateSpace, *, sigma: float,
                            eigenvalue: complex) -> NDArray[np.complex128]:
    """Continuous closed-loop poles of ``P(s)`` with ``u = sigma N(s) lam p``."""
    na, nc = agent.n_states, controller.n_states
    lam = _scalar(eigenvalue)
    M = np.zeros((na + nc, na + nc), dtype=_dtype(lam))
    M[:na, :na] = agent.A + sigma * lam * controller.D[0, 0] * agent.B @ agent.C
    M[:na, na:] = sigma * agent.B @ controller.C
    M[na:, :na] = lam * controller.B @ agent.C
    M[na:, na:] = controller.A
    return np.linalg.eigvals(M).astype(complex)


def agent_mode_matrix(agent: StateSpace, controller: StateSpace, *, sigma: float,
                      eigenvalue: complex, step: float, delay: int = 0,
                      agent_zoh: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                      controller_zoh: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                      ) -> NDArray[np.float64] | NDArray[np.complex128]:
    """One-step map of the sampled mode loop, state ``(x_agent, x_c, p_{k-1}, ..., p_{k-delay})``.

    Args:
        agent: ``p / u`` (:func:`agent_state_space`).
        controller: a SISO realisation of ``N(s)``.
        sigma: control gain (> 0).
        eigenvalue: the mode's eigenvalue ``lam`` of ``L_ii``.
        step: communication step ``h`` [s].
        delay: latency [communication steps] of the position the controller sees.
        agent_zoh, controller_zoh: ``discretise_zoh`` of each at ``step`` (recomputed when
            None).

    Returns:
        Square matrix of size ``n_agent + n_c + delay``.
    """
    Phi, Gam = agent_zoh if agent_zoh is not None else discretise_zoh(agent, step)
    Ad, Bd = controller_zoh if controller_zoh is not None else discretise_zoh(controller, step)
    na, nc, lam = agent.n_states, controller.n_states, _scalar(eigenvalue)
    size = na + nc + delay
    seen = np.zeros((1, size))
    if delay == 0:
        seen[0, :na] = agent.C[0]
    else:
        seen[0, size - 1] = 1.0
    M = np.zeros((size, size), dtype=_dtype(lam))
    M[:na, :na] = Phi
    M[:na, na:na + nc] = sigma * Gam @ controller.C
    M[:na, :] += sigma * controller.D[0, 0] * lam * Gam @ seen
    M[na:na + nc, na:na + nc] = Ad
    M[na:na + nc, :] += lam * Bd @ seen
    if delay:
        M[na + nc, :na] = agent.C[0]  # p_{k-1} <- p_k
        for j in range(1, delay):
            M[na + nc + j, na + nc + j - 1] = 1.0  # p_{k-j-1} <- p_{k-j}
    return M


def agent_mode_matrices(agent: StateSpace, controller: StateSpace, *, sigma: float,
                        eigenvalues: NDArray[np.float64], step: float, delay: int = 0,
                        agent_zoh: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                        controller_zoh: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                        ) -> NDArray[np.float64]:
    """:func:`agent_mode_matrix` of every real eigenvalue at once, shape ``(k, size, size)``,
    with the same operations per entry (an outer product with one term is one product)."""
    Phi, Gam = agent_zoh if agent_zoh is not None else discretise_zoh(agent, step)
    Ad, Bd = controller_zoh if controller_zoh is not None else discretise_zoh(controller, step)
    na, nc, lam = agent.n_states, controller.n_states, np.asarray(eigenvalues, dtype=float)
    size = na + nc + delay
    seen = np.zeros(size)
    if delay == 0:
        seen[:na] = agent.C[0]
    else:
        seen[size - 1] = 1.0
    M = np.zeros((lam.size, size, size))
    M[:, :na, :na] = Phi
    M[:, :na, na:na + nc] = sigma * Gam @ controller.C
    gain = sigma * controller.D[0, 0] * lam  # (k,)
    M[:, :na, :] += (gain[:, None] * Gam[:, 0][None, :])[:, :, None] * seen[None, None, :]
    M[:, na:na + nc, na:na + nc] = Ad
    M[:, na:na + nc, :] += (lam[:, None] * Bd[:, 0][None, :])[:, :, None] * seen[None, None, :]
    if delay:
        M[:, na + nc, :na] = agent.C[0]
        for j in range(1, delay):
            M[:, na + nc + j, na + nc + j - 1] = 1.0
    return M
