"""niswarm.orchestrator.master: the co-simulation master.

Stage 3 of a run: a frozen :class:`SystemStructure` (agents, graph matrices, time grid,
FMU choices) is run by an :class:`Execution` — slaves (FMU instances) + stages (what
changes a signal between them, :class:`Signal`) + an :class:`Algorithm` — watched by
:class:`Observer` s; :func:`plan_steps` decides how it steps (:class:`StepPlan`).  The FMU
adapter (:class:`FmuUnit`, :class:`Slave`, the batched calls, niswarm's own ctypes FMI 2.0
binding) is the only code in niswarm that calls FMI functions; a :class:`ProxySlave` runs
an untrusted FMU's instance in a worker process through that same adapter.

The stages themselves (noise, radio, wind, failures, ...) live in
:mod:`niswarm.orchestrator.stages`; their old names here still work for one release, with
a ``DeprecationWarning``.
"""

import importlib
import warnings
from typing import Any

from ._algorithm import Algorithm, AlgorithmKind, JacobiAlgorithm, SequentialAlgorithm, algorithm_for
from ._events import BlockEvent, FailureCause, Observer, RunStatus, StartEvent, StatusKind, StepEvent
from ._execution import Execution
from ._guards import DivergenceError, NotFiniteError
from ._interrupt import (
    InterruptLatch,
    SignalWatchdog,
    Terminated,
    interrupt_reason,
    interrupted_status,
    signal_watchdog,
    terminate_as_interrupt,
)
from ._observers import Progress, Recorder
from ._plan import AUTO_THREADS_MIN_AGENTS, LoopPath, StepPlan, plan_steps
from ._proxy import FmuCrashed, FmuWorker, ProxySlave, SlaveFactory
from ._slave import FmuError, FmuUnit, PortBlock, Slave
from ._slave_protocol import SlaveProtocol
from ._stage import (
    AgentCrashed,
    AgentFailed,
    CommandPoint,
    CommandStage,
    ExecutionControl,
    GraphChanged,
    InputStage,
    KernelLibrary,
    Measurement,
    MeasureStage,
    NativeContext,
    NativeKernel,
    PortAddresses,
    Signal,
    Stage,
    TimedActions,
    WorldPoint,
    WorldStage,
    XiPoint,
    XiStage,
    stage_signal,
)
from ._structure import AgentSlaves, FmuChoice, SystemStructure, bumpless_states, plant_of
from ._units import FmuUnitCache

Manipulator = MeasureStage  # the name of a measurement stage before stages had signals

__all__ = [
    "AUTO_THREADS_MIN_AGENTS",
    "AgentCrashed", "AgentFailed", "AgentSlaves", "Algorithm", "algorithm_for", "AlgorithmKind", "BlockEvent",
    "bumpless_states", "CommandPoint", "CommandStage", "DivergenceError", "Execution",
    "ExecutionControl", "FailureCause", "FmuChoice", "FmuCrashed", "FmuError", "FmuUnit",
    "FmuUnitCache",
    "FmuWorker", "GraphChanged", "InputStage", "InterruptLatch", "interrupt_reason", "interrupted_status",
    "JacobiAlgorithm", "KernelLibrary", "LoopPath",
    "Manipulator", "Measurement", "MeasureStage", "NativeContext", "NativeKernel", "NotFiniteError",
    "Observer", "plan_steps", "plant_of", "PortAddresses", "PortBlock", "Progress", "ProxySlave",
    "Recorder", "RunStatus", "SequentialAlgorithm", "Signal", "signal_watchdog", "SignalWatchdog",
    "Slave", "SlaveFactory",
    "SlaveProtocol", "Stage", "stage_signal", "StartEvent", "StatusKind", "StepEvent", "StepPlan",
    "SystemStructure", "terminate_as_interrupt", "Terminated", "TimedActions", "WorldPoint", "WorldStage",
    "XiPoint", "XiStage",
]

# names that moved to niswarm.orchestrator.stages (deprecated here for one release)
_MOVED = {
    "AgentFailures", "BernoulliLoss", "Channel", "CommandDownlink", "CommandKalmanFilter",
    "DirectedLinkStatistics", "DrydenTurbulence", "EstimatorStatistics", "FailureEvent",
    "FixHold", "GilbertElliottLoss", "LinkNetwork", "LinkStatistics", "LossProcess",
    "OnboardEstimator", "PositionDelay", "PositionNoise", "PositionOutliers", "RadioLink",
    "RandomStream", "ShapingFilter", "WindField", "WindSource",
    "dryden_filter", "link_generator", "stream_generator",
}
# the failure theory: where theory lives (deprecated here for one release)
_THEORY = {"certify_remaining": "niswarm.orchestrator.scenario", "remaining_topology": "niswarm.models",
           # the signal deferral has one home, with the publish it guards
           "signals_held": "niswarm.orchestrator.results"}
# the batch machinery that is no longer public here (deprecated for one release)
_INTERNAL = {"BatchLibrary", "LoopFailure", "LoopPhase", "NativeLoop", "RealBatch", "RealCall", "StepBatch",
             "callable_from_c"}


def __getattr__(name: str) -> Any:
    if name in _THEORY:
        warnings.warn(f"niswarm.orchestrator.master.{name} moved to {_THEORY[name]}",
                      DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(_THEORY[name]), name)
    if name in _MOVED:
        warnings.warn(f"niswarm.orchestrator.master.{name} moved to niswarm.orchestrator.stages",
                      DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module("niswarm.orchestrator.stages"), name)
    if name in _INTERNAL:
        warnings.warn(f"niswarm.orchestrator.master.{name} moved to niswarm.orchestrator.master.native",
                      DeprecationWarning, stacklevel=2)
        return getattr(importlib.import_module(".native", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
