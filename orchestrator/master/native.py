"""niswarm.orchestrator.master.native: the batch machinery under the execution.

Not the nouns a user needs (those are in :mod:`niswarm.orchestrator.master`): the batched
FMI calls, the C step loop and the FMU instance arena, public for the benchmarks and tests
that drive them.
"""

from ._arena import InstanceArena, huge_pages_available
from ._batch import (
    BatchLibrary,
    LoopFailure,
    LoopPhase,
    NativeLoop,
    PlantPorts,
    RealBatch,
    RealCall,
    StepBatch,
    callable_from_c,
    port_addresses,
)
from ._exit_guard import exit_guard

__all__ = ["BatchLibrary", "InstanceArena", "LoopFailure", "LoopPhase", "NativeLoop", "PlantPorts", "RealBatch",
           "RealCall", "StepBatch", "callable_from_c", "exit_guard", "huge_pages_available", "port_addresses"]
