"""niswarm.orchestrator: scenarios, the co-simulation master, results and the CLI.

A run goes through four stages, one sub-package each:

1. :mod:`~niswarm.orchestrator.scenario` — a TOML file (or text, or a dict) becomes a
   frozen, validated :class:`Scenario` (:func:`load_scenario`, :func:`loads_scenario`);
2. :class:`SystemStructure` (in :mod:`~niswarm.orchestrator.master`) — agent order, graph
   matrices, formation weights, time grid and FMU choices, built from the scenario and the
   FMUs :func:`build_scenario_fmus` made for it;
3. :class:`Execution` (in :mod:`~niswarm.orchestrator.master`) — the FMU instances stepped
   by an :class:`Algorithm`, watched by :class:`Observer` s, the measurement changed by
   :class:`Manipulator` s;
4. :mod:`~niswarm.orchestrator.results` — the :class:`Recording`, the files of a run
   directory and the :class:`Results` reader.

:func:`run_scenario` does all four.
"""

from niswarm.models import __version__

from ._fmus import ScenarioFmus, build_scenario_fmus, scenario_requests
from ._run import RunResult, run_scenario, with_plant
from .master import (
                     Algorithm,
                     AlgorithmKind,
                     BlockEvent,
                     Execution,
                     FmuError,
                     JacobiAlgorithm,
                     LoopPath,
                     Manipulator,
                     Measurement,
                     Observer,
                     PositionDelay,
                     PositionNoise,
                     Progress,
                     Recorder,
                     RunStatus,
                     SequentialAlgorithm,
                     StartEvent,
                     StatusKind,
                     StepEvent,
                     SystemStructure,
                     algorithm_for,
)
from .results import Recording, RecordingError, Results, compute_metrics, load_recording
from .scenario import (
                     LoadedScenario,
                     PlantKind,
                     Problem,
                     Scenario,
                     ScenarioError,
                     ScenarioSignals,
                     certify,
                     format_certificate,
                     load_scenario,
                     loads_scenario,
                     validate_file,
                     validate_scenario,
)

__all__ = [
    "__version__",
    "Algorithm", "AlgorithmKind", "BlockEvent", "Execution", "FmuError", "JacobiAlgorithm",
    "LoadedScenario", "LoopPath",
    "Manipulator", "Measurement", "Observer", "PlantKind", "PositionDelay", "PositionNoise",
    "Problem", "Progress", "Recorder", "Recording", "RecordingError", "Results", "RunResult",
    "RunStatus", "Scenario", "ScenarioError", "ScenarioFmus", "ScenarioSignals",
    "SequentialAlgorithm", "StartEvent", "StatusKind", "StepEvent", "SystemStructure",
    "algorithm_for", "build_scenario_fmus", "certify", "compute_metrics", "format_certificate",
    "load_recording", "load_scenario", "loads_scenario", "run_scenario", "scenario_requests",
    "validate_file", "validate_scenario", "with_plant",
]
