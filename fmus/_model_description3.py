"""modelDescription.xml (FMI 3.0 Co-Simulation) and sources/buildDescription.xml of a model.

The FMI 3.0 twin of :func:`~niswarm.fmus._model_description.model_description_xml`: the same
variables with the same names, value references, units, start values and dependencies, as
scalar ``<Float64>`` variables (a master maps the ports of both FMUs alike), then the
independent variable ``time`` (FMI 3.0 requires one) after them.  ``<ModelStructure>`` lists
``<Output>`` and ``<InitialUnknown>`` elements whose dependencies are value references.
The sources' file list moves from the model description (FMI 2.0 ``<SourceFiles>``) to
``sources/buildDescription.xml``, which lets ``fmpy compile`` and other tools rebuild the
binary.  Byte-reproducible: no date or host name.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from niswarm.models import DiscreteModel, LinearModel, StaticModel, Variable

from ._codegen import AnyModel, normalised_model
from ._model_description import (
    _INTEGRATION_STEP,
    _STRUCTURED_NAME,
    ModelDescriptionInput,
    _num,
    _unit_definitions,
    initial_dependencies,
    output_dependencies,
)

__all__ = ["TIME_VARIABLE", "model_description3_xml", "build_description_xml"]

TIME_VARIABLE = "time"


def _float64(v: Variable, vr: int, causality: str, variability: str, initial: str | None,
             with_start: bool) -> str:
    attrs = (f"    <Float64 name={quoteattr(v.name)} valueReference=\"{vr}\""
             f" description={quoteattr(v.description or v.name)}"
             f" causality=\"{causality}\" variability=\"{variability}\"")
    if initial is not None:
        attrs += f" initial=\"{initial}\""
    attrs += f" unit={quoteattr(v.unit)}"
    if with_start:
        attrs += f" start=\"{_num(v.start)}\""
    return attrs + "/>"


def _variables(inputs: tuple[Variable, ...], outputs: tuple[Variable, ...],
               params: tuple[Variable, ...]) -> list[str]:
    lines = ["  <ModelVariables>"]
    vr = 0
    for group, causality, variability, initial, start in (
            (inputs, "input", "continuous", None, True),
            (outputs, "output", "continuous", "calculated", False),
            (params, "parameter", "fixed", "exact", True)):
        for v in group:
            lines.append(_float64(v, vr, causality, variability, initial, start))
            vr += 1
    lines.append(f"    <Float64 name=\"{TIME_VARIABLE}\" valueReference=\"{vr}\""
                 " description=\"simulation time\" causality=\"independent\""
                 " variability=\"continuous\" unit=\"s\"/>")
    lines.append("  </ModelVariables>")
    return lines


def _deps(vrs: list[int]) -> str:
    return " ".join(str(v) for v in vrs)


def _model_structure(model: AnyModel) -> list[str]:
    cont = normalised_model(model)
    nu, ny = len(cont.inputs), len(cont.outputs)
    step = output_dependencies(cont)
    init = initial_dependencies(cont, free_state=isinstance(model, StaticModel))
    lines = ["  <ModelStructure>"]
    lines += [f"    <Output valueReference=\"{nu + k}\" dependencies=\"{_deps(step[k])}\"/>"
              for k in range(ny)]
    for k in range(ny):
        on_u, on_p = init[k]
        deps = list(on_u) + [nu + ny + j for j in on_p]
        lines.append(f"    <InitialUnknown valueReference=\"{nu + k}\" dependencies=\"{_deps(deps)}\"/>")
    lines.append("  </ModelStructure>")
    return lines


def _annotations(extra: dict[str, str]) -> list[str]:
    if not extra:
        return []
    lines = ["  <Annotations>", '    <Annotation type="org.niswarm">', "      <Extra>"]
    lines += [f"        <Entry key={quoteattr(k)} value={quoteattr(extra[k])}/>"
              for k in sorted(extra)]
    lines += ["      </Extra>", "    </Annotation>", "  </Annotations>"]
    return lines


def model_description3_xml(model: AnyModel, info: ModelDescriptionInput) -> str:
    """The complete FMI 3.0 modelDescription.xml text of the FMU of ``model``
    (``info.guid`` is its instantiationToken; ``info.source_files`` go to the build
    description instead)."""
    linear = isinstance(model, LinearModel | DiscreteModel | StaticModel)  # no integration_step
    cont = normalised_model(model)
    params = cont.parameters
    if not linear:
        params = params + (Variable(_INTEGRATION_STEP.name, _INTEGRATION_STEP.unit,
                                    info.integration_step, _INTEGRATION_STEP.description),)
    names = [v.name for v in (*cont.inputs, *cont.outputs, *params)] + [TIME_VARIABLE]
    naming = "structured" if all(_STRUCTURED_NAME.match(n) for n in names) else "flat"
    step_hint = info.integration_step if not linear else 1e-3
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<fmiModelDescription",
             '  fmiVersion="3.0"',
             f"  modelName={quoteattr(cont.name)}",
             f"  instantiationToken={quoteattr(info.guid)}",
             f"  description={quoteattr(cont.description)}",
             f"  generationTool={quoteattr(info.generation_tool)}",
             f'  variableNamingConvention="{naming}">',
             f"  <CoSimulation modelIdentifier={quoteattr(cont.name)}",
             '    needsExecutionTool="false" canBeInstantiatedOnlyOncePerProcess="false"',
             '    canGetAndSetFMUState="true" canSerializeFMUState="true"',
             '    providesDirectionalDerivatives="false" providesAdjointDerivatives="false"',
             '    providesPerElementDependencies="false" canHandleVariableCommunicationStepSize="true"',
             '    maxOutputDerivativeOrder="0" providesIntermediateUpdate="false"',
             '    mightReturnEarlyFromDoStep="false" canReturnEarlyAfterIntermediateUpdate="false"',
             '    hasEventMode="false" providesEvaluateDiscreteStates="false"/>']
    lines += _unit_definitions([v.unit for v in (*cont.inputs, *cont.outputs, *params)] + ["s"])
    lines += ["  <LogCategories>",
              '    <Category name="logStatusError" description="errors"/>',
              '    <Category name="logStatusWarning" description="warnings"/>',
              '    <Category name="logAll" description="every message"/>',
              "  </LogCategories>",
              f'  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="{_num(step_hint)}"/>']
    lines += _variables(cont.inputs, cont.outputs, params)
    lines += _model_structure(model)
    lines += _annotations(cont.extra)
    lines.append("</fmiModelDescription>")
    return "\n".join(lines) + "\n"


def build_description_xml(model_identifier: str, source_files: tuple[str, ...]) -> str:
    """``sources/buildDescription.xml``: one C99 build configuration of ``source_files``
    (linked with libm), what ``fmpy compile`` and other FMI 3.0 tools rebuild the binary from."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             '<fmiBuildDescription fmiVersion="3.0">',
             f"  <BuildConfiguration modelIdentifier={quoteattr(model_identifier)}>",
             '    <SourceFileSet language="C99">']
    lines += [f"      <SourceFile name={quoteattr(f)}/>" for f in source_files]
    lines += ["    </SourceFileSet>", '    <Library name="m"/>', "  </BuildConfiguration>",
              "</fmiBuildDescription>"]
    return "\n".join(lines) + "\n"
