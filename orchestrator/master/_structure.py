"""The system structure: the validated, frozen description of what the master runs.

Built once from a scenario (and the FMU files chosen for it), it holds everything
the execution needs that does not change during a run: agent order, graph matrices,
formation weights, time grid, which FMU each agent's plant and controller is, and
the parameter values to set on them.  It holds no FMU instance and no buffer.

Each agent's slaves are its *roles* (:meth:`AgentSlaves.roles`, in step order): the
controller, the plant and, with ``[estimator] kind = "imu-kalman"``, the on-board
estimator (``imu_kalman``), a third FMU stepped by the same master as the other two.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from niswarm.models import Laplacians, StateSpace, Topology, formation_weights, laplacians, plant_spec

from ..scenario import (
    DEFAULT_MEMORY_LIMIT,
    Agent,
    ControllerStart,
    EstimatorKind,
    FmuOverride,
    FmuProcess,
    LoadedScenario,
    Plant,
    PlantKind,
    Scenario,
    ScenarioSignals,
    expanded_ports,
    lps_estimator_parameters,
    ordered_agents,
    scenario_realisation,
    scenario_topology,
    whole_steps,
)

__all__ = ["FmuChoice", "AgentSlaves", "SystemStructure", "plant_of", "bumpless_states"]


@dataclass(frozen=True, slots=True)
class FmuChoice:
    """One FMU file for one role, with the port mapping and parameters to apply."""

    path: Path
    ports: Mapping[str, str]
    parameters: Mapping[str, float]
    process: FmuProcess = FmuProcess.IN  # ours run in process; third-party FMUs choose
    call_timeout: float = 10.0  # [s] per FMI call, out of process only
    memory_limit: int = DEFAULT_MEMORY_LIMIT  # [B] the worker's RLIMIT_DATA, out of process only
    # one of niswarm's own FMUs (they allocate through the FMI callbacks and free through them):
    # its instances come from the execution's arena (master/_arena.py); never for a third party
    arena: bool = False

    def variable_name(self, port: str) -> str:
        """The FMU's variable for a niswarm port (identity unless mapped)."""
        return self.ports.get(port, port)


@dataclass(frozen=True, slots=True)
class AgentSlaves:
    """An agent's FMUs, each with its parameters: its controller and plant, and its
    on-board ``estimator`` (None: the agent has none)."""

    name: str
    group: int
    plant: FmuChoice
    controller: FmuChoice
    estimator: FmuChoice | None = None

    def roles(self) -> tuple[tuple[str, FmuChoice], ...]:
        """(role, FMU) of every slave of the agent, in step order: controller, plant, then
        the estimator (it predicts over the step the plant has just been given its command
        for; the instances are independent, so any order gives the same bits)."""
        out = (("controller", self.controller), ("plant", self.plant))
        return out + ((("estimator", self.estimator),) if self.estimator is not None else ())


def plant_of(scenario: Scenario, agent: Agent) -> Plant:
    """The plant record in force for an agent (its own, else the scenario's)."""
    return agent.plant if agent.plant is not None else scenario.plant


def _initial_parameters(agent: Agent) -> dict[str, float]:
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
              controller_fmu: Path | None, estimator_fmu: Path | None = None) -> SystemStructure:
        """Assemble the structure; ``plant_fmus`` / ``controller_fmu`` are our built FMUs,
        used wherever the scenario names no third-party FMU; ``estimator_fmu`` is the
        built ``imu_kalman`` FMU, each agent's estimator when the scenario has
        ``[estimator] kind = "imu-kalman"``.

        Raises:
            ValueError: a scenario with an on-board estimator but no ``estimator_fmu``.
        """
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
        realisation = scenario_realisation(sc)
        xc0 = _initial_controller_states(sc, topology, lap, realisation, signals)
        agents = tuple(
            AgentSlaves(a.name, group_of[a.name],
                        _plant_choice(sc, loaded.base_dir, a, plant_fmus),
                        _controller_choice(sc, loaded.base_dir, controller_fmu, xc0[i]),
                        _estimator_choice(sc, a, estimator_fmu))
            for i, a in enumerate(ordered_agents(sc)))
        return cls(sc, loaded.source, topology, sp.csr_array(lap.L_f), sp.csr_array(lap.L_tau),
                   formation_weights(topology), realisation, signals, agents,
                   sim.start_time, sim.communication_step, n_steps, events)


def _override(base_dir: Path, fmu: FmuOverride, extra: Mapping[str, float]) -> FmuChoice:
    return FmuChoice(base_dir / fmu.path, expanded_ports(fmu.ports), {**extra, **fmu.parameters},
                     fmu.process, fmu.call_timeout, fmu.memory_limit)


def _plant_choice(sc: Scenario, base_dir: Path, agent: Agent,
                  plant_fmus: Mapping[PlantKind, Path]) -> FmuChoice:
    plant = plant_of(sc, agent)
    params = {**_initial_parameters(agent), **plant.parameters}
    if sc.estimator.kind is EstimatorKind.CRAZYFLIE_EKF:  # the controller flies on the EKF
        params["state_estimate"] = 1.0
    if plant.fmu is not None:
        return _override(base_dir, plant.fmu, params)
    return FmuChoice(plant_fmus[plant.model], {}, params, arena=True)


def _estimator_choice(sc: Scenario, agent: Agent, estimator_fmu: Path | None) -> FmuChoice | None:
    """The agent's on-board estimator (``imu_kalman``), started at its initial position at
    rest, or None without ``[estimator] kind = "imu-kalman"``."""
    est = sc.estimator
    if est.kind not in (EstimatorKind.IMU_KALMAN, EstimatorKind.CRAZYFLIE_EKF):
        return None
    if estimator_fmu is None:
        raise ValueError(f"estimator.kind = {est.kind.value} needs the estimator FMU: build one "
                         "(niswarm.orchestrator.build_scenario_fmus) and pass 'estimator_fmu'")
    if est.kind is EstimatorKind.CRAZYFLIE_EKF:  # the firmware's defaults but the start and the LPS
        return FmuChoice(estimator_fmu, {}, {**{f"init_pos.{ax}": v for ax, v in zip("xyz", agent.position)},
                                             "init_yaw": agent.yaw, **lps_estimator_parameters(sc)},
                         arena=True)
    fix_std = est.fix_std or sc.measurement.position_noise_std
    plant = plant_of(sc, agent)
    gravity = 9.81
    if plant.fmu is None:
        gravity = plant.parameters.get("gravity", plant_spec(plant.model).parameter_defaults.get(
            "gravity", 9.81))
    params = {"acceleration_psd": est.acceleration_psd, "bias_psd": est.bias_psd,
              "fix_std": fix_std, "gate": est.gate, "gravity": gravity, "init_pos_std": fix_std,
              **{f"init_pos.{ax}": v for ax, v in zip("xyz", agent.position)}}
    return FmuChoice(estimator_fmu, {}, params, arena=True)


def bumpless_states(realisation: StateSpace, xi0: np.ndarray) -> np.ndarray:
    """Least-norm x_c(0) with C x_c + D xi(0) = 0 per axis: (m, n_c, 3) for xi0 (m, 3)."""
    C, D = np.asarray(realisation.C, dtype=float), float(np.asarray(realisation.D).ravel()[0])
    norm = float((C @ C.T).item())
    if norm == 0.0:
        if D != 0.0:
            raise ValueError("a bumpless start needs N(inf) = 0 or a realisation with C != 0")
        return np.zeros((xi0.shape[0], C.shape[1], 3))
    gain = -(C.T / norm) * D  # (n_c, 1)
    return np.einsum("c,md->mcd", gain[:, 0], xi0)


def _initial_controller_states(sc: Scenario, topology: Topology, lap: Laplacians,
                               realisation: StateSpace, signals: ScenarioSignals) -> np.ndarray:
    """x_c(0) per agent (m, n_c, 3): zero, explicit, or bumpless from xi(0) at the initial
    positions."""
    m, nc = len(topology.agents), realisation.A.shape[0]
    if sc.controller.start is ControllerStart.ZERO:
        return np.zeros((m, nc, 3))
    if sc.controller.start is ControllerStart.EXPLICIT:  # validated: n_c values per axis
        given = sc.controller.initial_state
        return np.array([np.column_stack([given[a.name].x, given[a.name].y, given[a.name].z])
                         if a.name in given else np.zeros((nc, 3)) for a in ordered_agents(sc)],
                        dtype=float).reshape(m, nc, 3)
    t0 = np.array([sc.simulation.start_time])
    p0 = np.array([a.position for a in ordered_agents(sc)])
    xi0 = lap.L_f @ (p0 - signals.formation(t0)[0]) + lap.L_tau @ signals.targets(t0)[0]
    return bumpless_states(realisation, xi0)


def _controller_choice(sc: Scenario, base_dir: Path, controller_fmu: Path | None,
                       xc0: np.ndarray) -> FmuChoice:
    """``xc0`` (n_c, 3): this agent's initial controller state (our FMU's ``init_xc``)."""
    if sc.controller.fmu is not None:
        return _override(base_dir, sc.controller.fmu, {})
    if controller_fmu is None:
        raise ValueError("no controller FMU: build one or name a third-party 'controller.fmu'")
    params = {"sigma": sc.controller.sigma}
    if np.any(xc0):
        params |= {f"init_xc.{ax}[{k + 1}]": float(xc0[k, d])
                   for d, ax in enumerate("xyz") for k in range(xc0.shape[0])}
    return FmuChoice(controller_fmu, {}, params, arena=True)
