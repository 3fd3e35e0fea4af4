"""The FMUs a scenario needs, built from our models (controller for its N(s), plants)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from niswarm.fmus import BuiltFmu, build_fmu
from niswarm.models import controller_model, double_integrator_model, quadcopter_model

from ._scenario import PlantKind, Scenario
from ._structure import scenario_realisation
from ._system import plant_of

__all__ = ["ScenarioFmus", "build_scenario_fmus"]


@dataclass(frozen=True, slots=True)
class ScenarioFmus:
    controller: BuiltFmu
    plants: dict[PlantKind, BuiltFmu]

    def all(self) -> tuple[BuiltFmu, ...]:
        return (self.controller, *self.plants.values())


def _plant_model(kind: PlantKind):  # noqa: ANN202 - a ContinuousModel
    return {PlantKind.QUADCOPTER: quadcopter_model,
            PlantKind.DOUBLE_INTEGRATOR: double_integrator_model}[kind]()


def build_scenario_fmus(scenario: Scenario, out_dir: Path, *,
                        plant_override: PlantKind | None = None) -> ScenarioFmus:
    """Build the controller FMU for the scenario's N(s) and sigma, and each plant kind used.

    ``plant_override`` replaces every agent's plant model kind (CLI ``--plant``).
    """
    ss = scenario_realisation(scenario)
    step = scenario.simulation.integration_step
    controller = build_fmu(controller_model(ss.A, ss.B, ss.C, ss.D, sigma=scenario.controller.sigma),
                           out_dir, integration_step=step)
    kinds = {plant_override} if plant_override else {
        plant_of(scenario, a.name).model for a in scenario.agents
        if plant_of(scenario, a.name).fmu is None}
    plants = {kind: build_fmu(_plant_model(kind), out_dir, integration_step=step)
              for kind in sorted(kinds)}
    return ScenarioFmus(controller, plants)
