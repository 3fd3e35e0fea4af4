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

``JacobiAlgorithm`` (for comparison with generic masters such as libcosim)
    1. read every output first: y_i(t_k) from plants and u_i from controllers, whose
       inputs still hold xi(t_{k-1});
    2. compute xi(t_k); write xi to controllers and the u read in 1. to plants.
    Consequence: the feedthrough term sigma*D*xi reaches the plant one step late; the
    result still converges at first order in h but differs at finite h.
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

    def exchange(self, ex: "Execution", k: int) -> None: ...

    def advance(self, ex: "Execution", k: int) -> None: ...


class SequentialAlgorithm:
    """Read y, compute xi, controller (with feedthrough), then plant; then step all."""

    kind = AlgorithmKind.SEQUENTIAL

    def exchange(self, ex: "Execution", k: int) -> None:
        ex.read_plants()
        ex.compute_xi(k)
        ex.write_xi()   # every controller's input first ...
        ex.read_u()     # ... then its output: controllers are independent, so this equals
        ex.write_u()    # the per-agent order write xi_i, read u_i, write u_i

    def advance(self, ex: "Execution", k: int) -> None:
        ex.step_all(k)


class JacobiAlgorithm:
    """All outputs are read before any input is written (one-step feedthrough delay)."""

    kind = AlgorithmKind.JACOBI

    def exchange(self, ex: "Execution", k: int) -> None:
        ex.read_plants()
        ex.read_u()
        ex.compute_xi(k)
        ex.write_xi()
        ex.write_u()

    def advance(self, ex: "Execution", k: int) -> None:
        ex.step_all(k)


def algorithm_for(kind: AlgorithmKind) -> Algorithm:
    return {AlgorithmKind.SEQUENTIAL: SequentialAlgorithm,
            AlgorithmKind.JACOBI: JacobiAlgorithm}[kind]()
