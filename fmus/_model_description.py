"""modelDescription.xml (FMI 2.0 Co-Simulation) of a niswarm model, byte-reproducible.

Variables are listed inputs, outputs, parameters, then ``integration_step`` (ODE models
only); a variable's value reference is its position from 0, its ModelStructure index its
position from 1.  Output dependencies come from CasADi Jacobian sparsity: in step mode
``output(x, u, p)`` w.r.t. ``u``; at initialisation ``output(init(p), u, p)`` w.r.t.
``u`` and ``p``.  No date or host name is written, so the text is a pure function of the
model and the builder's versions.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from xml.sax.saxutils import quoteattr

import casadi as ca

from niswarm.models import ContinuousModel, DiscreteModel, LinearModel, StaticModel, Variable

from ._codegen import AnyModel, normalised_model
from ._units import BASE_UNITS, base_unit_exponents

__all__ = ["ModelDescriptionInput", "model_description_xml", "output_dependencies",
           "initial_dependencies"]

_STRUCTURED_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+(,[0-9]+)*\])?"
                              r"(\.[A-Za-z_][A-Za-z0-9_]*(\[[0-9]+(,[0-9]+)*\])?)*\Z")
_INTEGRATION_STEP = Variable("integration_step", "s", 1e-3,
                             "fixed RK4 sub-step of fmi2DoStep (the last sub-step of a "
                             "communication step is shortened to land on it)")


@dataclass(frozen=True, slots=True)
class ModelDescriptionInput:
    """What the model description needs besides the model."""

    guid: str
    source_files: tuple[str, ...]
    integration_step: float
    generation_tool: str


def _sparsity_rows(sp: ca.Sparsity) -> list[list[int]]:
    """Column indices of the nonzeros of each row of ``sp``."""
    rows: list[list[int]] = [[] for _ in range(sp.size1())]
    for r, c in zip(sp.get_triplet()[0], sp.get_triplet()[1]):
        rows[r].append(c)
    return [sorted(set(r)) for r in rows]


def _symbols(model: ContinuousModel, sym: type) -> tuple[ca.SX | ca.MX, ...]:
    return (sym.sym("x", len(model.states)), sym.sym("u", len(model.inputs)),
            sym.sym("p", len(model.parameters)))


def _with_symbols(model: ContinuousModel, build: Callable[..., list[list[int]] | list]) -> list:
    """``build(x, u, p)`` with SX symbols (exact zero propagation), MX if SX cannot evaluate."""
    try:
        return build(*_symbols(model, ca.SX))
    except RuntimeError:
        return build(*_symbols(model, ca.MX))


def output_dependencies(model: ContinuousModel) -> list[list[int]]:
    """For each output, the input positions it depends on directly (step mode)."""
    def build(x: ca.SX | ca.MX, u: ca.SX | ca.MX, p: ca.SX | ca.MX) -> list[list[int]]:
        y = ca.reshape(model.output(x, u, p), -1, 1)
        return _sparsity_rows(ca.jacobian_sparsity(y, u))
    return _with_symbols(model, build)


def initial_dependencies(model: ContinuousModel, *, free_state: bool = False
                         ) -> list[tuple[list[int], list[int]]]:
    """For each output at initialisation, (input positions, parameter positions).

    ``free_state``: the state at initialisation is not ``init(p)`` but set by the FMU
    (the time of a static model), so it stays a free symbol."""
    def build(x: ca.SX | ca.MX, u: ca.SX | ca.MX, p: ca.SX | ca.MX) -> list:
        x0 = x if free_state else ca.reshape(model.init(p), -1, 1)
        y = ca.reshape(model.output(x0, u, p), -1, 1)
        return list(zip(_sparsity_rows(ca.jacobian_sparsity(y, u)),
                        _sparsity_rows(ca.jacobian_sparsity(y, p))))
    return _with_symbols(model, build)


def _num(v: float) -> str:
    return repr(float(v))


def _unit_definitions(units: list[str]) -> list[str]:
    lines = ["  <UnitDefinitions>"]
    for unit in sorted(set(units)):
        exps = base_unit_exponents(unit)
        if not exps:
            lines.append(f"    <Unit name={quoteattr(unit)}/>")
            continue
        attrs = " ".join(f'{k}="{exps[k]}"' for k in BASE_UNITS if k in exps)
        lines += [f"    <Unit name={quoteattr(unit)}>", f"      <BaseUnit {attrs}/>",
                  "    </Unit>"]
    lines.append("  </UnitDefinitions>")
    return lines


def _scalar(v: Variable, vr: int, causality: str, variability: str, initial: str | None,
            with_start: bool) -> list[str]:
    head = (f"    <ScalarVariable name={quoteattr(v.name)} valueReference=\"{vr}\""
            f" description={quoteattr(v.description or v.name)}"
            f" causality=\"{causality}\" variability=\"{variability}\"")
    if initial is not None:
        head += f" initial=\"{initial}\""
    start = f" start=\"{_num(v.start)}\"" if with_start else ""
    return [head + ">", f"      <Real unit={quoteattr(v.unit)}{start}/>",
            "    </ScalarVariable>"]


def _variables(model: ContinuousModel, params: tuple[Variable, ...]) -> list[str]:
    lines = ["  <ModelVariables>"]
    vr = 0
    for v in model.inputs:
        lines.append(f"    <!-- index {vr + 1} -->")
        lines += _scalar(v, vr, "input", "continuous", None, True)
        vr += 1
    for v in model.outputs:
        lines.append(f"    <!-- index {vr + 1} -->")
        lines += _scalar(v, vr, "output", "continuous", "calculated", False)
        vr += 1
    for v in params:
        lines.append(f"    <!-- index {vr + 1} -->")
        lines += _scalar(v, vr, "parameter", "fixed", "exact", True)
        vr += 1
    lines.append("  </ModelVariables>")
    return lines


def _deps_attr(indices: list[int]) -> str:
    return " ".join(str(i) for i in indices)


def _model_structure(model: ContinuousModel, *, static: bool) -> list[str]:
    nu, ny = len(model.inputs), len(model.outputs)
    step = output_dependencies(model)
    init = initial_dependencies(model, free_state=static)
    lines = ["  <ModelStructure>", "    <Outputs>"]
    for k in range(ny):
        deps = [i + 1 for i in step[k]]
        lines.append(f"      <Unknown index=\"{nu + k + 1}\" dependencies=\"{_deps_attr(deps)}\"/>")
    lines += ["    </Outputs>", "    <InitialUnknowns>"]
    for k in range(ny):
        on_u, on_p = init[k]
        deps = [i + 1 for i in on_u] + [nu + ny + j + 1 for j in on_p]
        lines.append(f"      <Unknown index=\"{nu + k + 1}\" dependencies=\"{_deps_attr(deps)}\"/>")
    lines += ["    </InitialUnknowns>", "  </ModelStructure>"]
    return lines


def _vendor_annotations(extra: dict[str, str]) -> list[str]:
    if not extra:
        return []
    lines = ["  <VendorAnnotations>", '    <Tool name="niswarm">', "      <Extra>"]
    lines += [f"        <Entry key={quoteattr(k)} value={quoteattr(extra[k])}/>"
              for k in sorted(extra)]
    lines += ["      </Extra>", "    </Tool>", "  </VendorAnnotations>"]
    return lines


def model_description_xml(model: AnyModel, info: ModelDescriptionInput) -> str:
    """The complete modelDescription.xml text of the FMU of ``model``."""
    static = isinstance(model, StaticModel)
    linear = isinstance(model, LinearModel | DiscreteModel) or static  # no integration_step
    cont = normalised_model(model)
    params = cont.parameters
    if not linear:
        params = params + (Variable(_INTEGRATION_STEP.name, _INTEGRATION_STEP.unit,
                                    info.integration_step, _INTEGRATION_STEP.description),)
    names = [v.name for v in (*cont.inputs, *cont.outputs, *params)]
    naming = "structured" if all(_STRUCTURED_NAME.match(n) for n in names) else "flat"
    step_hint = info.integration_step if not linear else 1e-3
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             "<fmiModelDescription",
             '  fmiVersion="2.0"',
             f"  modelName={quoteattr(cont.name)}",
             f"  guid={quoteattr(info.guid)}",
             f"  description={quoteattr(cont.description)}",
             f"  generationTool={quoteattr(info.generation_tool)}",
             f'  variableNamingConvention="{naming}">',
             f"  <CoSimulation modelIdentifier={quoteattr(cont.name)}",
             '    needsExecutionTool="false" canHandleVariableCommunicationStepSize="true"',
             '    canInterpolateInputs="false" maxOutputDerivativeOrder="0"',
             '    canRunAsynchronuously="false" canBeInstantiatedOnlyOncePerProcess="false"',
             '    canNotUseMemoryManagementFunctions="false" canGetAndSetFMUstate="true"',
             '    canSerializeFMUstate="true" providesDirectionalDerivative="false">',
             "    <SourceFiles>"]
    lines += [f"      <File name={quoteattr(f)}/>" for f in info.source_files]
    lines += ["    </SourceFiles>", "  </CoSimulation>"]
    lines += _unit_definitions([v.unit for v in (*cont.inputs, *cont.outputs, *params)])
    lines += ["  <LogCategories>",
              '    <Category name="logStatusError" description="errors"/>',
              '    <Category name="logStatusWarning" description="warnings"/>',
              '    <Category name="logAll" description="every message"/>',
              "  </LogCategories>",
              f'  <DefaultExperiment startTime="0.0" stopTime="10.0" stepSize="{_num(step_hint)}"/>']
    lines += _vendor_annotations(cont.extra)
    lines += _variables(cont, params)
    lines += _model_structure(cont, static=static)
    lines.append("</fmiModelDescription>")
    return "\n".join(lines) + "\n"
