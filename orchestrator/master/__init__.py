"""niswarm.orchestrator.master: the co-simulation master.

Stage 3 of a run: a frozen :class:`SystemStructure` (agents, graph matrices, time grid,
FMU choices) is run by an :class:`Execution` (FMU instances — slaves — and buffers)
under an :class:`Algorithm`, watched by :class:`Observer` s and with the measurement
changed by :class:`Manipulator` s.  The FMU adapter (:class:`FmuUnit`, :class:`Slave`,
the batched calls) is the only code in niswarm that calls FMI functions.
"""

from ._algorithm import (Algorithm, AlgorithmKind, JacobiAlgorithm, SequentialAlgorithm,
                         algorithm_for)
from ._batch import (BatchLibrary, LoopFailure, LoopPhase, NativeLoop, RealBatch, RealCall,
                     StepBatch, callable_from_c)
from ._execution import (BlockEvent, Execution, LoopPath, Manipulator, Measurement, Observer,
                         RunStatus, StartEvent, StatusKind, StepEvent)
from ._manipulators import PositionDelay, PositionNoise
from ._observers import Progress, Recorder
from ._slave import FmuError, FmuUnit, PortBlock, Slave
from ._structure import AgentSlaves, FmuChoice, SystemStructure, bumpless_states, plant_of

__all__ = [
    "AgentSlaves", "Algorithm", "AlgorithmKind", "BatchLibrary", "BlockEvent", "Execution",
    "FmuChoice", "LoopFailure", "LoopPath", "LoopPhase", "NativeLoop", "callable_from_c",
    "FmuError", "FmuUnit", "JacobiAlgorithm", "Manipulator", "Measurement", "Observer",
    "PortBlock", "PositionDelay", "PositionNoise", "Progress", "RealBatch", "RealCall",
    "Recorder", "RunStatus", "SequentialAlgorithm", "Slave", "StartEvent", "StatusKind",
    "StepBatch", "StepEvent", "SystemStructure", "algorithm_for", "bumpless_states", "plant_of",
]
