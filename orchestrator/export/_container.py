"""One container FMU (FMI 2.0 Co-Simulation) holding the whole swarm.

Built with fmpy's container FMU (``fmpy.container_fmu``, fmpy >= 0.3.32, already a
niswarm dependency; a prebuilt container binary for x86_64 Linux, Windows and macOS): the
plants, controllers and the base station are nested under ``resources/``, the
connections are the system's, and the container exposes

* every parameter of every instance as ``<instance>.<variable>`` (start = the
  scenario's value), so a tool that imports one FMU can change any of them;
* outputs ``<agent>.pos.*``, ``<agent>.xi.*``, ``<agent>.u.*``, ``<agent>.h.*`` and
  ``<target>.r.*`` for plotting.

The container steps its components with a fixed internal step equal to the scenario's
communication step and exchanges values between them after each step (a Jacobi
schedule); see docs/export.md for how its results compare.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import attrs
from fmpy.container_fmu.cli import create_container_fmu
from fmpy.container_fmu.config import Component, Configuration, Connection
from fmpy.model_description import (
    CoSimulation,
    DefaultExperiment,
    ModelDescription,
    ModelVariable,
    Unknown,
)

from ..results import write_bytes_atomic
from ._system import ExportedSystem, model_description
from ._xml import GENERATION_TOOL, number

__all__ = ["container_output_name", "write_container"]


def container_output_name(instance: str, port: str, system: ExportedSystem) -> str:
    """The container's name for an instance output: ``<agent>.<port>`` for a plant or
    controller, under niswarm's port name whatever the FMU calls it (``cf1.pos.x``,
    ``cf1.u.x``), the variable itself for the base station."""
    inst = system.instance(instance)
    return port if inst.agent is None else f"{inst.agent}.{port}"


def _guid(system: ExportedSystem) -> str:
    text = "\n".join([system.name, *(f"{i.name}:{i.fmu.name}:{sorted(i.parameters.items())}"
                                     for i in system.instances)])
    d = hashlib.sha256(text.encode()).hexdigest()
    return f"{{{d[0:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}}}"


def _float64(variable: ModelVariable) -> ModelVariable:
    return attrs.evolve(variable, type="Float64")


def _configuration(system: ExportedSystem) -> Configuration:
    components: dict[str, Component] = {}
    variables: dict[str, dict[str, ModelVariable]] = {}
    descriptions: dict[Path, ModelDescription] = {}
    for inst in system.instances:
        if inst.fmu not in descriptions:
            descriptions[inst.fmu] = model_description(inst)
        md = descriptions[inst.fmu]
        components[inst.name] = Component(name=inst.name, filename=inst.fmu, modelDescription=md)
        variables[inst.name] = {v.name: v for v in md.modelVariables}
    # fmpy 0.3.32 writes a connection's type as the component variable's: FMI 2 "Real"
    # is not a type its container binary parses, so connect Float64 copies (same vr).
    connections = [Connection(components[c.source], [_float64(variables[c.source][c.output])],
                              components[c.target], [_float64(variables[c.target][c.input])])
                   for c in system.connections]
    mappings: dict[ModelVariable, list] = {}
    # The container binary reserves value reference 0 for the independent variable.
    real = "Float64" if system.fmi == 3 else "Real"
    exposed: list[ModelVariable] = [ModelVariable(type=real, variability="continuous",
                                                  causality="independent", name="time")]
    for inst in system.instances:
        for key, value in inst.parameters.items():
            v = ModelVariable(type=real, variability="fixed", causality="parameter",
                              initial="exact", name=f"{inst.name}.{key}", start=number(value))
            v.description = variables[inst.name][key].description
            exposed.append(v)
            mappings[v] = [(components[inst.name], variables[inst.name][key])]
    for inst_name, var, port in system.outputs:
        v = ModelVariable(type=real, variability="continuous", causality="output",
                          initial="calculated",
                          name=container_output_name(inst_name, port, system))
        exposed.append(v)
        mappings[v] = [(components[inst_name], variables[inst_name][var])]
    md = ModelDescription(
        fmiVersion="3.0" if system.fmi == 3 else "2.0", modelName=f"{system.name}_container",
        instantiationToken=_guid(system), description=(
            f"niswarm swarm '{system.name}': {len(system.agents)} plants, "
            f"{len(system.agents)} controllers and the base station in one container "
            f"(fmpy container FMU; Jacobi exchange every {system.step:g} s)"),
        generationTool=GENERATION_TOOL,
        defaultExperiment=DefaultExperiment(startTime=number(system.start_time),
                                            stopTime=number(system.stop_time),
                                            stepSize=number(system.step)),
        coSimulation=CoSimulation(modelIdentifier="container_fmu",
                                  fixedInternalStepSize=system.step),
        modelVariables=exposed)
    for v in exposed:  # no inputs: every output depends on parameters and time only
        if v.causality == "output":
            md.outputs.append(Unknown(variable=v))
            md.initialUnknowns.append(Unknown(variable=v))
    return Configuration(parallelDoStep=False, modelDescription=md,
                         components=list(components.values()), connections=connections,
                         variableMappings=mappings)


def write_container(system: ExportedSystem, path: Path) -> Path:
    """Write the container ``.fmu`` (atomically) and return its path: an FMI 3.0 container
    when ``system.fmi`` is 3 (fmpy's container binary hosts FMI 2.0 and 3.0 components)."""
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="niswarm-container-") as tmp:
        unzip = Path(tmp) / "unzip"
        unzip.mkdir()
        target = Path(tmp) / "container.fmu"
        create_container_fmu(_configuration(system), unzip, target)
        write_bytes_atomic(path, target.read_bytes())
    return path
