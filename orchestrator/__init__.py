"""niswarm.orchestrator: scenarios, the co-simulation master, results and the CLI.

A run goes through four stages, one sub-package each:

1. :mod:`~niswarm.orchestrator.scenario` — a TOML file (or text, or a dict) becomes a
   frozen, validated :class:`Scenario` (:func:`load_scenario`, :func:`loads_scenario`);
2. :class:`SystemStructure` (in :mod:`~niswarm.orchestrator.master`) — agent order, graph
   matrices, formation weights, time grid and FMU choices, built from the scenario and the
   FMUs :func:`build_scenario_fmus` made for it;
3. :class:`Execution` (in :mod:`~niswarm.orchestrator.master`) — slaves (the FMU
   instances) + stages (:mod:`~niswarm.orchestrator.stages`: what changes a signal between
   them) + an :class:`Algorithm`, watched by :class:`Observer` s;
4. :mod:`~niswarm.orchestrator.results` — the :class:`Recording`, the files of a run
   directory and the :class:`Results` reader.

:func:`run_scenario` does all four.

Names resolve lazily (PEP 562): ``import niswarm.orchestrator`` costs nothing, so the
``niswarm`` command starts at once and imports only what its subcommand uses.
"""

from __future__ import annotations

import importlib
import sys
from importlib import metadata
from typing import TYPE_CHECKING, Any

__all__ = [
    "__version__",
    "Algorithm", "AlgorithmKind", "BlockEvent", "Execution", "FailureCause", "FmuError", "JacobiAlgorithm",
    "LoadedScenario", "LoopPath",
    "Manipulator", "Measurement", "Observer", "PlantKind", "PositionDelay", "PositionNoise",
    "Problem", "Progress", "Recorder", "Recording", "RecordingError", "Results", "RunResult",
    "RunStatus", "Scenario", "ScenarioError", "ScenarioFmus", "ScenarioSignals",
    "SequentialAlgorithm", "Signal", "Stage", "StartEvent", "StatusKind", "StepEvent", "SystemStructure",
    "algorithm_for", "build_estimator_fmu", "build_scenario_fmus", "certify", "ekf_sizes", "compute_metrics",
    "format_certificate",
    "load_recording", "load_scenario", "loads_scenario", "run_scenario", "scenario_requests",
    "validate_file", "validate_scenario", "with_plant",
]

_WHERE = {
    "ScenarioFmus": "._fmus",
    "build_estimator_fmu": "._fmus",
    "build_scenario_fmus": "._fmus",
    "ekf_sizes": "._fmus",
    "scenario_requests": "._fmus",
    "RunResult": "._run",
    "run_scenario": "._run",
    "with_plant": ".scenario",
    "Algorithm": ".master",
    "AlgorithmKind": ".master",
    "BlockEvent": ".master",
    "Execution": ".master",
    "FailureCause": ".master",
    "FmuError": ".master",
    "JacobiAlgorithm": ".master",
    "LoopPath": ".master",
    "Manipulator": ".master",
    "Measurement": ".master",
    "Observer": ".master",
    "PositionDelay": ".stages",
    "PositionNoise": ".stages",
    "Signal": ".master",
    "Stage": ".master",
    "Progress": ".master",
    "Recorder": ".master",
    "RunStatus": ".master",
    "SequentialAlgorithm": ".master",
    "StartEvent": ".master",
    "StatusKind": ".master",
    "StepEvent": ".master",
    "SystemStructure": ".master",
    "algorithm_for": ".master",
    "Recording": ".results",
    "RecordingError": ".results",
    "Results": ".results",
    "compute_metrics": ".results",
    "load_recording": ".results",
    "LoadedScenario": ".scenario",
    "PlantKind": ".scenario",
    "Problem": ".scenario",
    "Scenario": ".scenario",
    "ScenarioError": ".scenario",
    "ScenarioSignals": ".scenario",
    "certify": ".scenario",
    "format_certificate": ".scenario",
    "load_scenario": ".scenario",
    "loads_scenario": ".scenario",
    "validate_file": ".scenario",
    "validate_scenario": ".scenario",
}

try:  # what niswarm.models._version sets, without importing niswarm.models (≈ 0.5 s)
    __version__: str = metadata.version("niswarm")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
if "niswarm" in sys.modules:
    sys.modules["niswarm"].__version__ = __version__  # the namespace package's, like every sub-package

if TYPE_CHECKING:

    from ._fmus import ScenarioFmus, build_estimator_fmu, build_scenario_fmus, ekf_sizes, scenario_requests
    from ._run import RunResult, run_scenario
    from .master import (
        Algorithm,
        AlgorithmKind,
        BlockEvent,
        Execution,
        FailureCause,
        FmuError,
        JacobiAlgorithm,
        LoopPath,
        Manipulator,
        Measurement,
        Observer,
        Progress,
        Recorder,
        RunStatus,
        SequentialAlgorithm,
        Signal,
        Stage,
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
        with_plant,
    )
    from .stages import PositionDelay, PositionNoise


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'niswarm.orchestrator' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name], __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
