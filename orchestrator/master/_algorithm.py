"""Master algorithms: how values move between slaves at each communication point.

Both algorithms run, at every communication point ``t_k = t0 + k h``, the three
phases :meth:`exchange` (read outputs, compute, write inputs), then observers, then
:meth:`advance` (step every slave from t_k to t_{k+1}).  They differ in the order of
reads and writes inside :meth:`exchange`:

``SequentialAlgorithm`` (the default; the paper's base station)
    1. read every plant's position y_i(t_k) (positions only: output feedback);
    2. evaluate h(t_k) and r(t_k); compute xi = L_f (y - h) + L_tau r (sparse);
    3. write xi_i to controller i, then read u_i(t_k) from it: the controller's
       direct feedthrough (N(inf) != 0) acts within the same communication point;
    4. write u_i to plant i (held constant over [t_k, t_{k+1}): zero-order hold).
    Consequence: this is exactly the sampled-data loop of
    ``niswarm.models.sampled_reference``; against the continuous-time loop its error is
    first order in h (the hold on u), with no extra delay.

``JacobiAlgorithm`` (what a generic master, libcosim, does with the exported swarm)
    The base station is treated as what it is in an exported system (``niswarm export``):
    one more FMU, stepped with the others, whose outputs are read before any input is
    written.  At k = 0 every feedthrough is propagated, as libcosim's initialisation
    does: y(0) -> xi(0) -> u(0) = sigma (C x_c(0) + D xi(0)) (the sequential exchange).
    At k >= 1:
    1. xi(t_k) = L_f (y(t_{k-1}) - h(t_k)) + L_tau r(t_k): the base station's output after
       its step, its inputs still holding the positions measured at t_{k-1};
    2. read y_i(t_k) from plants and u_i from controllers, whose inputs still hold
       xi(t_{k-1});
    3. write xi(t_k) to controllers and the u read in 2. to plants.
    Consequence: the base station and the controller's feedthrough sigma*D*xi each add
    one communication step of delay; the result still converges at first order in h
    but differs at finite h.  It reproduces libcosim on an exported system exactly.
"""

from __future__ import annotations

import enum
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from ._execution import Execution

__all__ = ["Algorithm", "AlgorithmKind", "SequentialAlgorithm", "JacobiAlgorithm", "algorithm_for"]


class AlgorithmKind(enum.StrEnum):
    SEQUENTIAL = "sequential"
    JACOBI = "jacobi"


class Algorithm(Protocol):
    """Per communication point k: ``exchange`` (reads and writes), observers, ``advance``."""

    kind: AlgorithmKind

    def exchange(self, ex: Execution, k: int) -> None: ...

    def advance(self, ex: Execution, k: int) -> None: ...


class SequentialAlgorithm:
    """Read y, compute xi, controller (with feedthrough), then plant; then step all."""

    kind = AlgorithmKind.SEQUENTIAL

    def exchange(self, ex: Execution, k: int) -> None:
        ex.read_plants()
        ex.compute_xi(k)
        ex.write_xi()   # every controller's input first ...
        ex.read_u()     # ... then its output: controllers are independent, so this equals
        ex.write_u()    # the per-agent order write xi_i, read u_i, write u_i

    def advance(self, ex: Execution, k: int) -> None:
        ex.step_all(k)


class JacobiAlgorithm:
    """All outputs (the base station's too) are read before any input is written; at
    k = 0 every feedthrough is propagated first, as libcosim's initialisation does."""

    kind = AlgorithmKind.JACOBI

    def exchange(self, ex: Execution, k: int) -> None:
        if k == 0:  # initialisation: y(0) -> xi(0) -> u(0) = sigma (C x_c(0) + D xi(0))
            SequentialAlgorithm().exchange(ex, k)
            return
        ex.compute_xi(k)  # from the positions measured at k - 1 (the base station's inputs)
        ex.read_plants()
        ex.read_u()       # controllers' inputs still hold xi(t_{k-1})
        ex.write_xi()
        ex.write_u()

    def advance(self, ex: Execution, k: int) -> None:
        ex.step_all(k)


def algorithm_for(kind: AlgorithmKind) -> Algorithm:
    return {AlgorithmKind.SEQUENTIAL: SequentialAlgorithm,
            AlgorithmKind.JACOBI: JacobiAlgorithm}[kind]()
