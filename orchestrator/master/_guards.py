"""Guards on the plants' outputs at every communication point: a run that produces NaN,
inf or positions beyond the scenario's ``[simulation] position_bound`` stops with a status
naming the agent and the time (before a figure overflows and the results lose it)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._slave import FmuError

__all__ = ["DivergenceError", "NotFiniteError", "check_positions"]


class _Named(Protocol):
    name: str


class NotFiniteError(FmuError):
    """A signal an FMU gave (a position, a command) is NaN or inf."""


class DivergenceError(FmuError):
    """An agent's position left the bound ``‖y_i‖ ≤ position_bound``."""

    def __init__(self, agent: str, time: float, norm: float, bound: float) -> None:
        self.instance, self.call, self.time = agent, "position bound", time
        self.norm, self.bound = norm, bound
        RuntimeError.__init__(self, f"{agent} diverged at t = {time:.6g} s: |y| = {norm:.6g} m "
                                    f"exceeds [simulation] position_bound = {bound:g} m")


def check_positions(y: NDArray[np.float64], *, bound: float, agents: Sequence[_Named],
                    plants: Sequence[_Named], time: float) -> None:
    """Raise when a row of ``y`` (m, 3) [m] is not finite or has a norm above ``bound`` [m].

    Args:
        y: the plants' positions (m, 3) [m], agent order; bound: [m].
        agents: the agents (named on divergence); plants: the plant slaves (named when a
            position is NaN or inf); both in the order of ``y``'s rows.
        time: the communication point [s].

    Raises:
        NotFiniteError: naming the plant, when a position is NaN or inf.
        DivergenceError: naming the agent, when ``‖y_i‖ > bound``.
    """
    norms = np.sqrt(np.einsum("ij,ij->i", y, y))  # fast; may overflow to inf: rechecked below
    if norms.max(initial=0.0) <= bound:  # False for NaN too
        return
    finite = np.isfinite(y).all(axis=1)
    if not finite.all():
        bad = int(np.flatnonzero(~finite)[0])
        raise NotFiniteError(plants[bad].name, "fmi2GetReal", time, "position is not finite (NaN or inf)")
    scale = np.abs(y).max(axis=1, keepdims=True)
    scale[scale == 0.0] = 1.0
    norms = scale[:, 0] * np.linalg.norm(y / scale, axis=1)  # no overflow below ~1.7e308
    over = np.flatnonzero(norms > bound)
    if over.size:
        bad = int(over[0])
        raise DivergenceError(agents[bad].name, time, float(norms[bad]), bound)
