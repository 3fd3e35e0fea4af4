"""The crazyflie plant as a formation agent: its firmware loops linearised at their rates.

The certificate's agents (:mod:`._agent_loop`) are per-axis linear maps ``p / u``.  For the
``crazyflie`` plant the loops are discrete (sensors and mixer at 1 kHz, attitude/rate PIDs at
500 Hz, velocity PIDs at 100 Hz), so its agent is the **exact one-communication-step map of
the linearised FMU**: the FMU's own step (``substeps`` RK4 sub-steps of 1 ms, each followed
by the firmware's tick; :func:`~._crazyflie.crazyflie_step_function`) differentiated by CasADi
about hover, with every quantiser (the int16/int32 truncations, the thrust rounding of the
base station, the 8-bit PWM) replaced by its unit-gain linear model.  The communication step
must be a whole number of 10 ms (the 100 Hz loop's period: the map is then the same every
step).  ``x_{k+1} = Phi x_k + Gamma u_k``, ``p_k = C x_k`` per axis (u held over the step;
the inputs a_cmd.x → pos.x, a_cmd.z → pos.z), reduced to its controllable and observable part
(the firmware's dead memory — e.g. the velocity PIDs' integrals in attitude mode — and the
noise states drop out).

:func:`discrete_agent_spectral_radius` is the certificate's sampled-data test for such an
agent (the mode matrices of :func:`~._agent_loop.agent_mode_matrix` with the exact map in
place of the zero-order hold of a continuous agent).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ._agent_loop import agent_mode_matrix
from ._cf_params import CrazyflieParams
from ._crazyflie import CRAZYFLIE_INPUT_NAMES, CRAZYFLIE_STATE_NAMES, TICK, crazyflie_step_function
from ._stability import siso_state_space
from ._tf import LTIError, StateSpace, TransferFunction, discretise_zoh

__all__ = ["CrazyflieAgentAxes", "DiscreteAgent", "crazyflie_agent", "crazyflie_linearisation",
           "discrete_agent_spectral_radius"]

_LOOP_PERIOD = 10  # ticks: the 100 Hz loop


@dataclass(frozen=True, slots=True)
class DiscreteAgent:
    """``x_{k+1} = Phi x_k + Gamma u_k``, ``p_k = C x_k`` over one communication step ``step``
    [s] (u held over the step)."""

    Phi: NDArray[np.float64]
    Gamma: NDArray[np.float64]
    C: NDArray[np.float64]
    step: float

    @property
    def n_states(self) -> int:
        return int(self.Phi.shape[0])

    def dc_rate(self, steps: int) -> NDArray[np.float64]:
        """The response ``p_k`` (k = 0..steps) to a unit step of u from rest."""
        x = np.zeros(self.n_states)
        out = []
        for _ in range(steps + 1):
            out.append(float(self.C[0] @ x))
            x = self.Phi @ x + self.Gamma[:, 0]
        return np.array(out)


@dataclass(frozen=True, slots=True)
class CrazyflieAgentAxes:
    """Per-axis discrete agents of the crazyflie plant (horizontal: x; vertical: z)."""

    horizontal: DiscreteAgent
    vertical: DiscreteAgent

    def items(self) -> tuple[tuple[str, DiscreteAgent], ...]:
        """``(("horizontal", P_xy), ("vertical", P_z))``."""
        return (("horizontal", self.horizontal), ("vertical", self.vertical))


def crazyflie_linearisation(params: CrazyflieParams | None = None, *, step: float = 0.01
                            ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(x0, A, B)``: hover state and the Jacobians of the FMU's step map over ``step``
    (quantisers linearised) with respect to the state and the inputs
    (:data:`CRAZYFLIE_STATE_NAMES`, :data:`CRAZYFLIE_INPUT_NAMES` order)."""
    p = CrazyflieParams() if params is None else params
    ticks = round(step / TICK)
    if ticks < 1 or abs(ticks * TICK - step) > 1e-12 or ticks % _LOOP_PERIOD:
        raise LTIError(f"'step' must be a whole multiple of {_LOOP_PERIOD * TICK:g} s, the firmware's "
                       f"100 Hz loop period (got {step!r})")
    fstep, init = crazyflie_step_function(substeps=ticks, quantise=False)
    pv = np.array(p.values())
    x0 = np.array(init(pv)).ravel()
    x, u = ca.MX.sym("x", len(CRAZYFLIE_STATE_NAMES)), ca.MX.sym("u", len(CRAZYFLIE_INPUT_NAMES))
    out = fstep(x, u, pv)
    jac = ca.Function("crazyflie_step_jacobian", [x, u], [ca.jacobian(out, x), ca.jacobian(out, u)])
    A, B = (np.array(m) for m in jac(x0, np.zeros(len(CRAZYFLIE_INPUT_NAMES))))
    return x0, A, B


def _connected(A: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.intp]:
    """The states that ``b`` reaches and that reach ``c`` through the nonzeros of ``A`` (the
    structurally controllable and observable part: the firmware's dead memory, unused
    filters and the noise states have exact zeros there)."""
    def closure(seed: NDArray[np.bool_], adjacency: NDArray[np.bool_]) -> NDArray[np.bool_]:
        seen = seed.copy()
        frontier = seed.copy()
        while frontier.any():
            nxt = adjacency[:, frontier].any(axis=1) & ~seen
            seen |= nxt
            frontier = nxt
        return seen

    nonzero = A != 0.0
    forward = closure(b != 0.0, nonzero)  # i <- j when A[i, j] != 0
    backward = closure(c != 0.0, nonzero.T)
    return np.flatnonzero(forward & backward)


def crazyflie_agent(params: CrazyflieParams | None = None, *, step: float = 0.01) -> CrazyflieAgentAxes:
    """The crazyflie plant's per-axis agents about hover for its ``setpoint_interface``
    (module docstring): the structurally controllable and observable states of the exact
    linearised step map (:func:`crazyflie_linearisation`).  Cached per (params, step); the
    matrices are read-only."""
    return _agent(CrazyflieParams() if params is None else params, float(step))


def _frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


@functools.lru_cache(maxsize=32)
def _agent(p: CrazyflieParams, step: float) -> CrazyflieAgentAxes:
    _, A, B = crazyflie_linearisation(p, step=step)
    axes = {}
    for axis, inp, out in (("horizontal", "a_cmd.x", "pos.x"), ("vertical", "a_cmd.z", "pos.z")):
        b = B[:, CRAZYFLIE_INPUT_NAMES.index(inp)]
        c = np.zeros(len(CRAZYFLIE_STATE_NAMES))
        c[CRAZYFLIE_STATE_NAMES.index(out)] = 1.0
        keep = _connected(A, b, c)
        axes[axis] = DiscreteAgent(_frozen(A[np.ix_(keep, keep)]), _frozen(b[keep, None]), _frozen(c[None, keep]),
                                   float(step))
    return CrazyflieAgentAxes(**axes)


def discrete_agent_spectral_radius(agent: DiscreteAgent, controller: TransferFunction | StateSpace, *,
                                   sigma: float, eigenvalues: Sequence[complex] | NDArray[Any],
                                   delay_steps: int = 0) -> float:
    """The largest spectral radius over the modes ``eigenvalues`` of the sampled formation
    loop with this agent, ``u = sigma N(s) lam p`` (N held over the step, exactly
    discretised) and ``delay_steps`` of latency on the position seen."""
    ss = siso_state_space(controller)
    zoh_c = discretise_zoh(ss, agent.step)
    stand_in = StateSpace(np.zeros((agent.n_states, agent.n_states)), agent.Gamma, agent.C, np.zeros((1, 1)))
    return max(float(np.max(np.abs(np.linalg.eigvals(agent_mode_matrix(
        stand_in, ss, sigma=sigma, eigenvalue=complex(lam) if np.imag(lam) else float(np.real(lam)),
        step=agent.step, delay=delay_steps, agent_zoh=(agent.Phi, agent.Gamma), controller_zoh=zoh_c)))))
        for lam in eigenvalues)
