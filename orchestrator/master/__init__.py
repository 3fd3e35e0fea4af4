"""niswarm.orchestrator.master: the co-simulation master.

Stage 3 of a run: a frozen :class:`SystemStructure` (agents, graph matrices, time grid,
FMU choices) is run by an :class:`Execution` (FMU instances — slaves — and buffers)
under an :class:`Algorithm`, watched by :class:`Observer` s and with the measurement
changed by :class:`Manipulator` s.  The FMU adapter (:class:`FmuUnit`, :class:`Slave`,
the batched calls, niswarm's own ctypes FMI 2.0 binding in ``_fmi2``) is the only code in
niswarm that calls FMI functions; a :class:`ProxySlave` runs an untrusted FMU's instance
in a worker process (:class:`FmuWorker`, made by :class:`SlaveFactory`) through that same
adapter.
"""

from ._algorithm import Algorithm, AlgorithmKind, JacobiAlgorithm, SequentialAlgorithm, algorithm_for
from ._batch import BatchLibrary, LoopFailure, LoopPhase, NativeLoop, RealBatch, RealCall, StepBatch, callable_from_c
from ._downlink import CommandDownlink
from ._estimator import CommandKalmanFilter
from ._execution import (
                         BlockEvent,
                         Execution,
                         LoopPath,
                         Manipulator,
                         Measurement,
                         Observer,
                         RunStatus,
                         StartEvent,
                         StatusKind,
                         StepEvent,
                         WindSource,
)
from ._failures import AgentFailures, FailureEvent, certify_remaining, remaining_topology
from ._guards import DivergenceError
from ._interrupt import Terminated, terminate_as_interrupt
from ._links import Channel, DirectedLinkStatistics, LinkNetwork
from ._manipulators import FixHold, PositionDelay, PositionNoise, PositionOutliers
from ._observers import Progress, Recorder
from ._onboard import EstimatorStatistics, OnboardEstimator
from ._proxy import FmuCrashed, FmuWorker, ProxySlave, SlaveFactory
from ._radio import BernoulliLoss, GilbertElliottLoss, LinkStatistics, LossProcess, RadioLink
from ._slave import FmuError, FmuUnit, PortBlock, Slave
from ._streams import RandomStream, link_generator, stream_generator
from ._structure import AgentSlaves, FmuChoice, SystemStructure, bumpless_states, plant_of
from ._wind import DrydenTurbulence, ShapingFilter, WindField, dryden_filter

__all__ = [
    "AgentFailures", "AgentSlaves", "Algorithm", "AlgorithmKind", "BatchLibrary", "BernoulliLoss",
    "CommandKalmanFilter", "DivergenceError", "EstimatorStatistics", "FixHold",
    "OnboardEstimator", "PositionOutliers", "DrydenTurbulence", "Execution", "FmuChoice",
    "FmuCrashed", "FmuError", "FmuUnit", "FmuWorker", "GilbertElliottLoss", "JacobiAlgorithm",
    "LinkStatistics", "LossProcess", "Manipulator", "Measurement", "Observer", "PortBlock",
    "PositionDelay", "PositionNoise", "Progress", "ProxySlave", "RadioLink", "RandomStream",
    "RealBatch", "RealCall", "Recorder", "RunStatus", "SequentialAlgorithm", "ShapingFilter",
    "Slave", "SlaveFactory", "StartEvent", "StatusKind", "StepBatch", "StepEvent",
    "SystemStructure", "Terminated", "WindField", "WindSource", "algorithm_for",
    "bumpless_states", "dryden_filter", "plant_of", "stream_generator",
    "terminate_as_interrupt",
    "FailureEvent", "certify_remaining", "remaining_topology",
    "BlockEvent", "LoopFailure", "LoopPath", "LoopPhase", "NativeLoop", "callable_from_c",
    "CommandDownlink",
    "Channel", "DirectedLinkStatistics", "LinkNetwork", "link_generator",
]
