"""The system structure: the validated, frozen description of what the master runs.

Built once from a scenario (and the FMU files chosen for it), it holds everything
the execution needs that does not change during a run: agent order, graph matrices,
formation weights, time grid, which FMU each agent's plant and controller is, and
the parameter values to set on them.  It holds no FMU instance and no buffer.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from niswarm.models import Laplacians, StateSpace, Topology, formation_weights, laplacians

from ._checks import whole_steps
from ._load import LoadedScenario
from ._scenario import FmuOverride, Plant, PlantKind, Scenario
from ._signals import ScenarioSignals
from ._structure import ordered_agents, scenario_realisation, scenario_topology

__all__ = ["Role", "FmuChoice", "AgentSlaves", "SystemStructure", "plant_of"]


class Role(enum.Enum):
    PLANT = "plant"
    CONTROLLER = "controller"


@dataclass(frozen=True, slots=True)
class FmuChoice:
    """One FMU file for one role, with the port mapping and parameters to apply."""

    path: Path
    ports: Mapping[str, str]
    parameters: Mapping[str, float]


@dataclass(frozen=True, slots=True)
class AgentSlaves:
    """An agent's two FMUs and its initial plant parameters."""

    name: str
    group: int
    plant: FmuChoice
    controller: FmuChoice


def plant_of(scenario: Scenario, agent_name: str) -> Plant:
    """The plant record in force for an agent (its own, else the scenario's)."""
    agent = next(a for a in scenario.agents if a.name == agent_name)
    return agent.plant if agent.plant is not None else scenario.plant


def _initial_parameters(scenario: Scenario, name: str) -> dict[str, float]:
    agent = next(a for a in scenario.agents if a.name == name)
    params = {f"init_pos.{ax}": v for ax, v in zip("xyz", agent.position)}
    params |= {f"init_vel.{ax}": v for ax, v in zip("xyz", agent.velocity)}
    if agent.yaw != 0.0:
        params["init_yaw"] = agent.yaw
    return params


@dataclass(frozen=True, slots=True, eq=False)
class SystemStructure:
    """Frozen run description: agents group by group, sparse L_f / L_tau, time grid.

    Communication points are ``t_k = t0 + k * step`` for ``k = 0 .. n_steps``.
    """

    scenario: Scenario
    source: Path | None
    topology: Topology
    L_f: sp.csr_array
    L_tau: sp.csr_array
    eta: np.ndarray
    realisation: StateSpace
    signals: ScenarioSignals
    agents: tuple[AgentSlaves, ...]
    t0: float
    step: float
    n_steps: int
    event_steps: tuple[int, ...]

    @property
    def agent_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.agents)

    @property
    def m(self) -> int:
        return len(self.agents)

    def time(self, k: int) -> float:
        """t_k = t0 + k * step (never accumulated)."""
        return self.t0 + k * self.step

    @classmethod
    def build(cls, loaded: LoadedScenario, *, plant_fmus: Mapping[PlantKind, Path],
              controller_fmu: Path | None) -> "SystemStructure":
        """Assemble the structure; ``plant_fmus`` / ``controller_fmu`` are our built FMUs,
        used wherever the scenario names no third-party FMU."""
        sc = loaded.scenario
        topology = scenario_topology(sc)
        lap: Laplacians = laplacians(topology)
        sim = sc.simulation
        n_steps = whole_steps(sim.duration, sim.communication_step)
        if n_steps is None:  # excluded by validation
            raise ValueError("'duration' must be a whole number of communication steps")
        signals = ScenarioSignals.from_scenario(sc)
        events = tuple(k for b in signals.breakpoints
                       if (k := whole_steps(b - sim.start_time, sim.communication_step)) is not None
                       and 0 < k < n_steps)
        group_of = {name: gi for gi, g in enumerate(sc.groups) for name in g.agents}
        agents = tuple(
            AgentSlaves(a.name, group_of[a.name],
                        _plant_choice(sc, loaded.base_dir, a.name, plant_fmus),
                        _controller_choice(sc, loaded.base_dir, controller_fmu))
            for a in ordered_agents(sc))
        return cls(sc, loaded.source, topology, sp.csr_array(lap.L_f), sp.csr_array(lap.L_tau),
                   formation_weights(topology), scenario_realisation(sc), signals, agents,
                   sim.start_time, sim.communication_step, n_steps, events)


def _override(base_dir: Path, fmu: FmuOverride, extra: Mapping[str, float]) -> FmuChoice:
    return FmuChoice(base_dir / fmu.path, dict(fmu.ports), {**extra, **fmu.parameters})


def _plant_choice(sc: Scenario, base_dir: Path, name: str,
                  plant_fmus: Mapping[PlantKind, Path]) -> FmuChoice:
    plant = plant_of(sc, name)
    params = {**_initial_parameters(sc, name), **plant.parameters}
    if plant.fmu is not None:
        return _override(base_dir, plant.fmu, params)
    return FmuChoice(plant_fmus[plant.model], {}, params)


def _controller_choice(sc: Scenario, base_dir: Path, controller_fmu: Path | None) -> FmuChoice:
    if sc.controller.fmu is not None:
        return _override(base_dir, sc.controller.fmu, {})
    if controller_fmu is None:
        raise ValueError("no controller FMU: build one or name a third-party 'controller.fmu'")
    return FmuChoice(controller_fmu, {}, {"sigma": sc.controller.sigma})
