"""The exported system: every FMU instance, its parameter values and every connection.

Format independent: the SSP, OSP and container writers all read one
:class:`ExportedSystem`, built from a validated scenario by :func:`exported_system`:

* per agent ``<agent>_plant`` (its plant FMU) and ``<agent>_controller`` (its controller
  FMU), with the parameters niswarm's own master sets (initial position, velocity and yaw,
  plant overrides, sigma, the controller's initial state when ``start = "bumpless"``) and
  the integration step of every niswarm FMU that has one; a third-party FMU's parameters
  are bound under its own variable names, through its port mapping (``init_pos.x`` ->
  whatever its ``ports`` name), and a name it lacks is refused;
* ``base_station``: the base-station FMU (``niswarm.models.base_station_model``), every
  weight, gain and signal parameter bound to the scenario's value;
* connections ``<agent>_plant.pos.* -> base_station.<agent>.pos.*``,
  ``base_station.<agent>.xi.* -> <agent>_controller.xi.*`` and
  ``<agent>_controller.u.* -> <agent>_plant.a_cmd.*`` (third-party FMUs through their port
  mapping).

What the exported FMUs cannot carry is refused (:class:`ExportRefused`), never dropped.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import fmpy
from fmpy.model_description import ModelDescription

from niswarm.fmus import build_fmu

from .. import build_scenario_fmus
from ..master import FmuChoice, SystemStructure
from ..scenario import LoadedScenario, Scenario, element_index, ordered_agents
from ..stages import export_refusals
from ._model import base_station_of

__all__ = [
    "BASE_STATION_INSTANCE",
    "ExportRefused",
    "ExportedConnection",
    "ExportedInstance",
    "ExportedSystem",
    "InstanceRole",
    "build_system",
    "exported_system",
    "model_description",
    "unexportable",
]

BASE_STATION_INSTANCE = "base_station"
_AXES = ("x", "y", "z")


class ExportRefused(ValueError):
    """The scenario uses features the exported FMUs cannot carry (each one named)."""

    def __init__(self, reasons: list[str]) -> None:
        self.reasons = list(reasons)
        super().__init__("cannot export this scenario without changing what it simulates:\n"
                         + "\n".join(f"  - {r}" for r in reasons))


class InstanceRole(enum.StrEnum):
    PLANT = "plant"
    CONTROLLER = "controller"
    BASE_STATION = "base_station"


@dataclass(frozen=True, slots=True)
class ExportedInstance:
    """One FMU instance: ``name``, the ``fmu`` file, ``parameters`` to bind (variable
    name -> value), its ``role``, the ``agent`` it belongs to (None: base station) and the
    FMU's ``model`` description as :func:`exported_system` read it (None: read it from
    ``fmu`` when needed; :func:`model_description`)."""

    name: str
    fmu: Path
    parameters: Mapping[str, float]
    role: InstanceRole
    agent: str | None = None
    model: ModelDescription | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True, slots=True)
class ExportedConnection:
    """``source.output -> target.input`` (one scalar Real, one to one)."""

    source: str
    output: str
    target: str
    input: str


@dataclass(frozen=True, slots=True)
class ExportedSystem:
    """Everything a writer needs.

    Attributes:
        name: the scenario's name.  description: its description.
        instances: base station first, then plant and controller of each agent, group by
            group.  connections: every connection.
        agents: agent names group by group; targets: target names.
        start_time, stop_time, step: the experiment [s] (communication step ``step``).
        fmi: the FMI version niswarm's FMUs were built as (2 or 3).
        outputs: what is worth recording (positions, xi, u, r, h), as (instance, the FMU's
            variable, niswarm's name: ``pos.x``, ``u.x``, the base station's own names).
    """

    name: str
    description: str
    instances: tuple[ExportedInstance, ...]
    connections: tuple[ExportedConnection, ...]
    agents: tuple[str, ...]
    targets: tuple[str, ...]
    start_time: float
    stop_time: float
    step: float
    outputs: tuple[tuple[str, str, str], ...]
    fmi: int = 2  # the FMI version of niswarm's FMUs in it (and of the container)

    def instance(self, name: str) -> ExportedInstance:
        """The instance called ``name``.

        Raises:
            KeyError: when there is none.
        """
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise KeyError(f"no instance {name!r} (instances: {[i.name for i in self.instances]})")

    @property
    def fmus(self) -> tuple[Path, ...]:
        """Every distinct FMU file, in first-use order."""
        return tuple(dict.fromkeys(i.fmu for i in self.instances))

    def fmi3_fmus(self) -> tuple[Path, ...]:
        """The FMI 3.0 FMUs among :attr:`fmus` (from their model descriptions)."""
        first = {i.fmu: i for i in reversed(self.instances)}  # each FMU's first instance
        return tuple(f for f in self.fmus if model_description(first[f]).fmiVersion.startswith("3"))


def model_description(instance: ExportedInstance) -> ModelDescription:
    """The model description of ``instance``'s FMU: the one :func:`exported_system` read, or
    read from the file (validated, as ``fmpy.read_model_description``)."""
    return instance.model if instance.model is not None else fmpy.read_model_description(str(instance.fmu))


def unexportable(scenario: Scenario) -> list[str]:
    """What of ``scenario`` the exported FMUs cannot carry (empty: exportable): each
    feature's own reason (``niswarm.orchestrator.stages.FEATURES``)."""
    return export_refusals(scenario)


def _described(fmu: Path, known: dict[Path, ModelDescription]) -> ModelDescription:
    """``fmu``'s model description, read once per file (``known``)."""
    if fmu not in known:
        known[fmu] = fmpy.read_model_description(str(fmu))
    return known[fmu]


def _bindings(choice: FmuChoice, instance: str, ours: bool, step: float,
              known: dict[Path, ModelDescription], missing: list[str]) -> dict[str, float]:
    """The parameters niswarm's master sets on ``choice``, under the FMU's own variable
    names (a third-party FMU's ``ports`` map ``init_pos.x`` etc. to them), plus the
    integration step of one of ``ours`` that has one.  A name the FMU lacks goes to
    ``missing``."""
    names = {v.name for v in _described(choice.path, known).modelVariables}
    params = {choice.variable_name(k): v for k, v in choice.parameters.items()}
    for port, name in choice.ports.items():
        if name not in names and element_index(name) is not None:
            missing.append(f"{instance}: port {port!r} is mapped to the array element {name!r} of "
                           f"{choice.path.name}: SSP 1.0 connectors and the container connect "
                           "whole variables (run it with niswarm; export needs scalar ports)")
    for port in choice.parameters:
        name = choice.variable_name(port)
        if name not in names and element_index(name) is None:
            mapped = f" (mapped to {name!r})" if name != port else " (no mapping in 'ports')"
            missing.append(f"{instance}: {choice.path.name} has no variable for niswarm's "
                           f"{port!r}{mapped}: map it in the FMU's 'ports'")
    if ours and "integration_step" in names and "integration_step" not in params:
        params["integration_step"] = step
    return params


def _check_file_names(instances: list[ExportedInstance]) -> None:
    """The writers put every FMU in one folder by file name: two different files with the
    same name would overwrite each other."""
    by_name: dict[str, set[Path]] = {}
    for inst in instances:
        by_name.setdefault(inst.fmu.name, set()).add(inst.fmu.resolve())
    clashes = {n: sorted(map(str, p)) for n, p in by_name.items() if len(p) > 1}
    if clashes:
        raise ExportRefused([f"different FMUs share the file name {n!r}: {paths}; rename one"
                             for n, paths in sorted(clashes.items())])


def exported_system(loaded: LoadedScenario, fmu_dir: Path, fmi: int | None = None) -> ExportedSystem:
    """Build every FMU the scenario needs (base station included) into ``fmu_dir`` and
    describe the whole closed loop.

    Args:
        loaded: the validated scenario.
        fmu_dir: where the FMUs are built.
        fmi: the FMI version of niswarm's FMUs (2 or 3; default: ``simulation.fmi``).

    Raises:
        ExportRefused: naming every feature that cannot be exported.
        niswarm.fmus.FmuBuildError: when an FMU cannot be built.
    """
    reasons = unexportable(loaded.scenario)
    if reasons:
        raise ExportRefused(reasons)
    return build_system(loaded, fmu_dir, fmi)


def build_system(loaded: LoadedScenario, fmu_dir: Path, fmi: int | None = None) -> ExportedSystem:
    """:func:`exported_system` of a scenario :func:`unexportable` found nothing in (each FMU's
    model description read once, kept in its instances)."""
    sc = loaded.scenario
    if fmi is not None and fmi != sc.simulation.fmi:
        sc = sc.model_copy(update={"simulation": sc.simulation.model_copy(update={"fmi": fmi})})
        loaded = LoadedScenario(sc, loaded.source, loaded.text)
    built = build_scenario_fmus(sc, fmu_dir)
    bs_model = base_station_of(sc)
    bs = build_fmu(bs_model, fmu_dir, fmi=sc.simulation.fmi)
    structure = SystemStructure.build(
        loaded, plant_fmus={k: b.path for k, b in built.plants.items()},
        controller_fmu=built.controller.path if built.controller else None)
    step = sc.simulation.integration_step
    known: dict[Path, ModelDescription] = {}
    ours = {b.path for b in built.plants.values()} | ({built.controller.path} if built.controller else set())
    missing: list[str] = []
    instances = [ExportedInstance(BASE_STATION_INSTANCE, bs.path,
                                  {v.name: v.start for v in bs_model.parameters},
                                  InstanceRole.BASE_STATION, model=_described(bs.path, known))]
    sensed: list[ExportedConnection] = []    # plant -> base station
    commanded: list[ExportedConnection] = []  # base station -> controller
    actuated: list[ExportedConnection] = []   # controller -> plant
    outputs: list[tuple[str, str, str]] = []
    for spec in structure.agents:
        plant, ctrl = f"{spec.name}_plant", f"{spec.name}_controller"
        instances += [ExportedInstance(plant, spec.plant.path,
                                       _bindings(spec.plant, plant, spec.plant.path in ours, step,
                                                 known, missing),
                                       InstanceRole.PLANT, spec.name, known[spec.plant.path]),
                      ExportedInstance(ctrl, spec.controller.path,
                                       _bindings(spec.controller, ctrl, spec.controller.path in ours,
                                                 step, known, missing),
                                       InstanceRole.CONTROLLER, spec.name, known[spec.controller.path])]
        for ax in _AXES:
            pos = spec.plant.variable_name(f"pos.{ax}")
            sensed.append(ExportedConnection(plant, pos, BASE_STATION_INSTANCE,
                                             f"{spec.name}.pos.{ax}"))
            commanded.append(ExportedConnection(BASE_STATION_INSTANCE, f"{spec.name}.xi.{ax}",
                                                ctrl, spec.controller.variable_name(f"xi.{ax}")))
            actuated.append(ExportedConnection(ctrl, spec.controller.variable_name(f"u.{ax}"),
                                               plant, spec.plant.variable_name(f"a_cmd.{ax}")))
            xi, h = f"{spec.name}.xi.{ax}", f"{spec.name}.h.{ax}"
            outputs += [(plant, pos, f"pos.{ax}"), (BASE_STATION_INSTANCE, xi, xi),
                        (ctrl, spec.controller.variable_name(f"u.{ax}"), f"u.{ax}"),
                        (BASE_STATION_INSTANCE, h, h)]
    outputs += [(BASE_STATION_INSTANCE, r, r) for t in sc.targets for ax in _AXES
                if (r := f"{t.name}.r.{ax}")]
    if missing:
        raise ExportRefused(missing)
    _check_file_names(instances)
    sim = sc.simulation
    return ExportedSystem(
        name=sc.name, description=sc.description, instances=tuple(instances),
        connections=(*sensed, *commanded, *actuated), agents=tuple(a.name for a in ordered_agents(sc)),
        targets=tuple(t.name for t in sc.targets), start_time=sim.start_time,
        stop_time=structure.time(structure.n_steps), step=sim.communication_step,
        outputs=tuple(outputs), fmi=sim.fmi)
