"""Read what an FMU offers (ports, parameters, dependencies) for ``niswarm fmus info``."""

from __future__ import annotations

import hashlib
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description
from fmpy.model_description import ScalarVariable

from ._archive import read_member

__all__ = ["PortInfo", "FmuInfo", "inspect_fmu", "format_fmu_info"]


@dataclass(frozen=True, slots=True)
class PortInfo:
    """One scalar variable of an FMU."""

    name: str
    value_reference: int
    causality: str
    variability: str
    unit: str | None
    start: float | None
    description: str
    type: str = "Real"  # FMI 2 type element: Real, Integer, Boolean, String or Enumeration


@dataclass(frozen=True, slots=True)
class FmuInfo:
    """The interface of one FMU file."""

    path: Path
    sha256: str
    model_name: str
    fmi_version: str
    guid: str
    description: str
    generation_tool: str
    co_simulation: bool
    model_exchange: bool
    platforms: tuple[str, ...]
    source_files: tuple[str, ...]
    inputs: tuple[PortInfo, ...]
    outputs: tuple[PortInfo, ...]
    parameters: tuple[PortInfo, ...]
    output_dependencies: tuple[tuple[str, tuple[str, ...] | None], ...]  # None: all inputs


def _port(v: ScalarVariable) -> PortInfo:
    start = getattr(v, "start", None)
    return PortInfo(name=v.name, value_reference=int(v.valueReference), causality=v.causality,
                    variability=v.variability, unit=v.unit or (v.declaredType.unit
                                                               if v.declaredType else None),
                    start=float(start) if start not in (None, "") else None,
                    description=v.description or "", type=str(v.type))


def _platforms(path: Path) -> tuple[str, ...]:
    with zipfile.ZipFile(path) as zf:
        dirs = {n.split("/")[1] for n in zf.namelist()
                if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")}
    return tuple(sorted(dirs))


def inspect_fmu(path: Path) -> FmuInfo:
    """The interface of the FMU at ``path`` (checked as an untrusted archive first)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"FMU {str(path)!r} does not exist")
    read_member(path, "modelDescription.xml")  # safety checks of the whole archive
    with tempfile.TemporaryDirectory(prefix="niswarm_info_") as tmp:
        md_dir = Path(tmp)
        with zipfile.ZipFile(path) as zf:
            (md_dir / "modelDescription.xml").write_bytes(zf.read("modelDescription.xml"))
        md = read_model_description(str(md_dir / "modelDescription.xml"))
    ports = [_port(v) for v in md.modelVariables]
    source_files: tuple[str, ...] = ()
    for interface in (md.coSimulation, md.modelExchange):
        if interface is not None and md.buildConfigurations:
            source_files = tuple(md.buildConfigurations[0].sourceFileSets[0].sourceFiles)
            break
    deps = tuple((u.variable.name, None if u.dependencies is None
                  else tuple(d.name for d in u.dependencies)) for u in md.outputs)
    return FmuInfo(
        path=path, sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
        model_name=md.modelName, fmi_version=md.fmiVersion, guid=md.guid,
        description=md.description or "", generation_tool=md.generationTool or "",
        co_simulation=md.coSimulation is not None, model_exchange=md.modelExchange is not None,
        platforms=_platforms(path), source_files=source_files,
        inputs=tuple(p for p in ports if p.causality == "input"),
        outputs=tuple(p for p in ports if p.causality == "output"),
        parameters=tuple(p for p in ports if p.causality == "parameter"),
        output_dependencies=deps)


def _port_line(p: PortInfo) -> str:
    start = "" if p.start is None else f" = {p.start:g}"
    unit = f" [{p.unit}]" if p.unit else ""
    return f"  {p.value_reference:>4}  {p.name}{unit}{start}  {p.description}"


def format_fmu_info(info: FmuInfo) -> str:
    """Human-readable text of :func:`inspect_fmu`'s result."""
    kinds = [k for k, on in (("Co-Simulation", info.co_simulation),
                             ("Model Exchange", info.model_exchange)) if on]
    lines = [f"{info.path}", f"  model      {info.model_name}: {info.description}",
             f"  FMI        {info.fmi_version} {' + '.join(kinds)}",
             f"  GUID       {info.guid}", f"  sha256     {info.sha256}",
             f"  tool       {info.generation_tool}",
             f"  binaries   {', '.join(info.platforms) or '(none)'}",
             f"  sources    {', '.join(info.source_files) or '(none)'}"]
    for title, ports in (("inputs", info.inputs), ("outputs", info.outputs),
                         ("parameters", info.parameters)):
        lines.append(f"{title} ({len(ports)}):")
        lines += [_port_line(p) for p in ports]
    lines.append("direct feedthrough:")
    feed = [(o, d) for o, d in info.output_dependencies if d is None or d]
    lines += [f"  {o} <- {'(all inputs)' if d is None else ', '.join(d)}" for o, d in feed]
    if not feed:
        lines.append("  (none)")
    return "\n".join(lines)
