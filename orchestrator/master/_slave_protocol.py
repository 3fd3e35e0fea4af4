"""The slave protocol: what the execution needs of one FMU instance.

Two classes implement it: :class:`~niswarm.orchestrator.master.Slave` (the instance in
niswarm's process, called through the FMU adapter) and
:class:`~niswarm.orchestrator.master.ProxySlave` (the instance in a worker process).  The
execution, the algorithms and the batch machinery are typed against this protocol; only
:attr:`SlaveProtocol.in_process` tells them apart (the C loop calls the FMI functions of an
in-process slave directly, through :meth:`~SlaveProtocol.function_address`).  Not
``runtime_checkable``: the addresses of an instance not yet instantiated (or out of process)
raise, so conformance is checked by the tests (tests/test_slave_protocol.py), member by member.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from ._slave import FmuUnit, PortBlock

__all__ = ["SlaveProtocol"]


class SlaveProtocol(Protocol):
    """One FMU instance. Call order: ``instantiate`` -> ``setup`` -> (``set_reals``) ->
    ``enter_initialization`` -> ``exit_initialization`` -> per step: ``set_block`` /
    ``get_block`` / ``do_step`` -> ``terminate`` -> ``free``.

    Attributes:
        unit: the FMU (opened in niswarm's process: names, value references, sha256).
        name: the instance name (e.g. ``cf1.plant``).
        time: the simulated time of the last call that set it (None before ``setup``).
    """

    unit: FmuUnit
    name: str
    time: float | None

    @property
    def in_process(self) -> bool:
        """Whether the instance lives in niswarm's process (its FMI functions have addresses
        the C loop may call)."""
        ...

    @property
    def component_address(self) -> int:
        """The ``fmi2Component`` (in process only; else an ``FmuError``)."""
        ...

    def function_address(self, name: str) -> int:
        """The address of FMI function ``name`` (in process only; else an ``FmuError``)."""
        ...

    def check(self, call: str, status: int) -> None:
        """Raise an ``FmuError`` when ``status`` is above fmi2Warning."""
        ...

    def variable_name(self, port: str) -> str:
        """The FMU's variable for a niswarm port (identity unless mapped)."""
        ...

    def block(self, ports: Sequence[str]) -> PortBlock:
        """A block of ``ports`` whose values move in one call."""
        ...

    def instantiate(self, *, logging: bool = False) -> None: ...

    def setup(self, *, start_time: float, stop_time: float | None = None) -> None: ...

    def set_reals(self, values: Mapping[str, float]) -> None: ...

    def enter_initialization(self) -> None: ...

    def exit_initialization(self) -> None: ...

    def terminate(self) -> None: ...

    def free(self) -> None: ...

    def set_block(self, block: PortBlock) -> None: ...

    def get_block(self, block: PortBlock) -> None: ...

    def do_step(self, time: float, step: float) -> None: ...
