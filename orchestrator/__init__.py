"""niswarm.orchestrator: scenarios, the co-simulation master, results and the CLI."""

from ._load import LoadedScenario, load_scenario, validate_file
from ._problems import Problem, ScenarioError
from ._scenario import Scenario
from ._signals import ScenarioSignals

__all__ = [
    "LoadedScenario",
    "Problem",
    "Scenario",
    "ScenarioError",
    "ScenarioSignals",
    "load_scenario",
    "validate_file",
]
