"""The FMUs a scenario needs, built from our models (controller for its N(s), plants)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from niswarm.fmus import BuiltFmu, build_all, scenario_requests

from ._scenario import PlantKind, Scenario

__all__ = ["ScenarioFmus", "build_scenario_fmus"]


@dataclass(frozen=True, slots=True)
class ScenarioFmus:
    """Built FMUs: the controller (None when the scenario names a third-party one) and
    one plant FMU per plant kind the scenario uses without a third-party FMU."""

    controller: BuiltFmu | None
    plants: dict[PlantKind, BuiltFmu]

    def all(self) -> tuple[BuiltFmu, ...]:
        return (*([self.controller] if self.controller else []), *self.plants.values())


def build_scenario_fmus(scenario: Scenario, out_dir: Path) -> ScenarioFmus:
    """Build (into ``out_dir``) every FMU of ours that ``scenario`` needs."""
    requests = scenario_requests(scenario)
    built = build_all(requests, out_dir)
    controller = next((b for r, b in zip(requests, built) if r.plant is None), None)
    plants = {r.plant: b for r, b in zip(requests, built) if r.plant is not None}
    return ScenarioFmus(controller, plants)
