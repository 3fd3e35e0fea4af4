"""Interface-only FMUs for validation tests: a zip holding just a modelDescription.xml.

``validate`` reads an FMU's model description and never loads its binary, so these
archives (no binaries) are enough to exercise every interface check.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from pathlib import Path

__all__ = ["Var", "write_fmu", "CONTROLLER_VARS", "PLANT_VARS"]

Var = tuple[str, str, str]  # (name, type element, causality)

CONTROLLER_VARS: tuple[Var, ...] = (
    *((f"xi.{a}", "Real", "input") for a in "xyz"),
    *((f"u.{a}", "Real", "output") for a in "xyz"),
)
PLANT_VARS: tuple[Var, ...] = (
    *((f"a_cmd.{a}", "Real", "input") for a in "xyz"),
    *((f"pos.{a}", "Real", "output") for a in "xyz"),
    *((f"init_{q}.{a}", "Real", "parameter") for q in ("pos", "vel") for a in "xyz"),
)

_START = {"Real": 'start="0.0"', "Integer": 'start="0"', "Boolean": 'start="false"',
          "String": 'start=""'}


def _fmi2(variables: Sequence[Var], *, cs: bool, me: bool) -> str:
    rows = []
    for name, kind, causality in variables:
        variability = (' variability="fixed"' if causality == "parameter"
                       else ' variability="discrete"' if kind != "Real" else "")
        initial = ' initial="exact"' if causality == "parameter" else ""
        start = _START[kind] if causality in ("parameter", "input") else ""
        rows.append(f'<ScalarVariable name="{name}" valueReference="{len(rows)}" '
                    f'causality="{causality}"{variability}{initial}><{kind} {start}/></ScalarVariable>')
    outputs = "".join(f'<Unknown index="{k + 1}"/>' for k, v in enumerate(variables)
                      if v[2] == "output")
    kinds = (('<CoSimulation modelIdentifier="m"/>' if cs else "")
             + ('<ModelExchange modelIdentifier="m"/>' if me else ""))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<fmiModelDescription fmiVersion="2.0" modelName="m" '
            'guid="{00000000-0000-0000-0000-000000000000}" numberOfEventIndicators="0">'
            f'{kinds}<ModelVariables>{"".join(rows)}</ModelVariables>'
            f'<ModelStructure>{"<Outputs>" + outputs + "</Outputs>" if outputs else ""}'
            '</ModelStructure></fmiModelDescription>')


def _fmi3_row(k: int, name: str, causality: str) -> str:
    extra = ' start="0"' if causality in ("input", "parameter") else ""
    extra += ' variability="fixed"' if causality == "parameter" else ""
    return f'<Float64 name="{name}" valueReference="{k}" causality="{causality}"{extra}/>'


def _fmi3(variables: Sequence[Var]) -> str:
    rows = '<Float64 name="time" valueReference="999" causality="independent"/>'
    rows += "".join(_fmi3_row(k, n, c) for k, (n, _, c) in enumerate(variables))
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<fmiModelDescription fmiVersion="3.0" modelName="m" '
            'instantiationToken="{00000000-0000-0000-0000-000000000000}">'
            f'<CoSimulation modelIdentifier="m"/><ModelVariables>{rows}</ModelVariables>'
            '<ModelStructure/></fmiModelDescription>')


def write_fmu(path: Path, variables: Sequence[Var], *, fmi: str = "2.0", cs: bool = True,
              me: bool = False) -> Path:
    """Write an FMU archive at ``path`` with ``variables`` (FMI 2.0 unless ``fmi="3.0"``)."""
    text = _fmi3(variables) if fmi == "3.0" else _fmi2(variables, cs=cs, me=me)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("modelDescription.xml", text)
    return path
