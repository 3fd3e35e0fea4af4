"""Read what an FMU offers (ports, parameters, dependencies) for ``niswarm fmus info``.

Everything here treats the FMU as untrusted input: the archive is checked first
(``_archive``), the model description must be UTF-8 FMI 2.0 or FMI 3.0 XML within the size
limit (FMI 3.0: its source files come from ``sources/buildDescription.xml``),
and whatever fmpy's parser raises becomes one :class:`InvalidFmuError` with a one-line
reason, so ``niswarm fmus info`` never prints a traceback.
"""

from __future__ import annotations

import hashlib
import re
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

from fmpy import read_model_description
from fmpy.model_description import ModelDescription, ScalarVariable, read_build_description

from ._archive import ArchiveLimits, UnsafeArchiveError, check_model_identifier, read_member

__all__ = ["PortInfo", "FmuInfo", "InvalidFmuError", "inspect_fmu", "format_fmu_info",
           "load_model_description", "FMI2_ONLY", "FMI2_AND_3"]

_VERSION = re.compile(rb"<fmiModelDescription\b[^>]*?\bfmiVersion\s*=\s*([\"'])(.*?)\1", re.S)
_MAX_REASON = 300
_DEFAULT_LIMITS = ArchiveLimits()
FMI2_ONLY = (2,)
FMI2_AND_3 = (2, 3)
_REAL_TYPES = ("Real", "Float32", "Float64")
_INTEGER_TYPES = ("Integer", "Enumeration", "Int8", "UInt8", "Int16", "UInt16", "Int32",
                  "UInt32", "Int64", "UInt64")


class InvalidFmuError(ValueError):
    """An FMU whose model description niswarm cannot read (the reason is one line)."""


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if (type(exc).__module__ == "builtins" and type(exc) is not Exception) or not text:
        text = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return text if len(text) <= _MAX_REASON else text[:_MAX_REASON - 3] + "..."


def _major(version: str | None) -> int | None:
    """2 for ``"2.0"``, 3 for ``"3.0"`` (and its revisions ``"3.0.x"``), else None."""
    if version == "2.0":
        return 2
    if version is not None and (version == "3.0" or version.startswith("3.0.")):
        return 3
    return None


def _versions_text(fmi_versions: tuple[int, ...]) -> str:
    return " and ".join(f"FMI {v}.0" for v in fmi_versions)


def load_model_description(data: bytes, *, fmi_versions: tuple[int, ...] = FMI2_ONLY) -> ModelDescription:
    """Parse the bytes of a ``modelDescription.xml`` (validated by fmpy's schema).

    Args:
        data: the file's bytes.
        fmi_versions: the FMI major versions accepted (:data:`FMI2_ONLY`, the default, or
            :data:`FMI2_AND_3`).

    Raises:
        InvalidFmuError: not UTF-8, not an accepted FMI version, not well-formed, not valid
            against the schema, or a modelIdentifier that is not a plain file name.
    """
    accepted = _versions_text(fmi_versions)
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InvalidFmuError(f"modelDescription.xml is not UTF-8 (FMI 2.0 requires it): "
                              f"byte {exc.start} is {data[exc.start:exc.start + 1]!r}") from exc
    found = _VERSION.search(data[:1 << 16])
    version = found.group(2).decode("utf-8", "replace") if found else None
    if _major(version) not in fmi_versions:
        what = "no fmiVersion attribute" if version is None else f"FMI version {version!r}"
        raise InvalidFmuError(f"modelDescription.xml: {what}; niswarm reads {accepted} only")
    with tempfile.TemporaryDirectory(prefix="niswarm_md_") as tmp:
        xml = Path(tmp, "modelDescription.xml")
        xml.write_bytes(data)
        try:
            md = read_model_description(str(xml))
        except Exception as exc:  # noqa: BLE001 - fmpy/lxml raise bare Exception and others
            raise InvalidFmuError(f"modelDescription.xml is not a valid FMI {version} model "
                                  f"description: {_one_line(exc).replace(tmp, '')}") from exc
    if _major(md.fmiVersion) not in fmi_versions:
        raise InvalidFmuError(f"modelDescription.xml: FMI version {md.fmiVersion!r}; "
                              f"niswarm reads {accepted} only")
    for interface in (md.coSimulation, md.modelExchange, getattr(md, "scheduledExecution", None)):
        if interface is not None:
            try:
                check_model_identifier(interface.modelIdentifier)
            except UnsafeArchiveError as exc:
                raise InvalidFmuError(f"modelDescription.xml: {exc}") from exc
    return md


@dataclass(frozen=True, slots=True)
class PortInfo:
    """One variable of an FMU (FMI 3.0 arrays: ``shape`` holds each dimension, a fixed size
    or the name of the variable that holds it; ``start`` is then the start text)."""

    name: str
    value_reference: int
    causality: str
    variability: str
    unit: str | None
    start: float | int | bool | str | None  # typed by ``type``
    description: str
    type: str = "Real"  # FMI 2: Real, Integer, Boolean, String, Enumeration; FMI 3: Float64, ...
    shape: tuple[int | str, ...] = ()  # () for a scalar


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
    scheduled_execution: bool = False  # FMI 3.0 only


def _start(v: ScalarVariable) -> float | int | bool | str | None:
    start = getattr(v, "start", None)
    if start is None or (start == "" and v.type != "String"):
        return None
    if getattr(v, "dimensions", None):
        return str(start)  # an array's start values, as written
    if v.type in _REAL_TYPES:
        return float(start)
    if v.type in _INTEGER_TYPES:
        return int(start)
    if v.type == "Boolean":
        return str(start).strip().lower() in ("true", "1")
    return str(start)


def _port(v: ScalarVariable) -> PortInfo:
    try:
        start = _start(v)
    except ValueError as exc:  # the schema checks types; this is a last line of defence
        raise InvalidFmuError(f"variable {v.name!r}: start {v.start!r} is not a "
                              f"{v.type}") from exc
    unit = v.unit or (getattr(v.declaredType, "unit", None) if v.declaredType else None)
    return PortInfo(name=v.name, value_reference=int(v.valueReference), causality=v.causality,
                    variability=v.variability, unit=unit, start=start,
                    description=v.description or "", type=str(v.type), shape=_shape(v))


def _shape(v: ScalarVariable) -> tuple[int | str, ...]:
    dims = []
    for d in getattr(v, "dimensions", None) or ():
        if d.start is not None:
            dims.append(int(d.start))
        else:
            dims.append(d.variable.name if d.variable is not None else f"vr {d.valueReference}")
    return tuple(dims)


def _build_description_files(path: Path, limits: ArchiveLimits) -> tuple[str, ...]:
    """The source files of the first build configuration in ``sources/buildDescription.xml``
    (FMI 3.0), or () when the FMU has none."""
    try:
        data = read_member(path, "sources/buildDescription.xml", limits=limits)
    except KeyError:
        return ()
    with tempfile.TemporaryDirectory(prefix="niswarm_bd_") as tmp:
        xml = Path(tmp, "buildDescription.xml")
        xml.write_bytes(data)
        try:
            configs = read_build_description(str(xml))
        except Exception as exc:  # noqa: BLE001 - fmpy/lxml raise bare Exception and others
            raise InvalidFmuError(f"sources/buildDescription.xml is not valid: "
                                  f"{_one_line(exc).replace(tmp, '')}") from exc
    sets = configs[0].sourceFileSets if configs else []
    return tuple(sets[0].sourceFiles) if sets else ()


def _platforms(path: Path) -> tuple[str, ...]:
    with zipfile.ZipFile(path) as zf:
        dirs = {n.split("/")[1] for n in zf.namelist()
                if n.startswith("binaries/") and n.count("/") >= 2 and not n.endswith("/")}
    return tuple(sorted(dirs))


def inspect_fmu(path: Path, *, limits: ArchiveLimits = _DEFAULT_LIMITS) -> FmuInfo:
    """The interface of the FMU at ``path`` (checked as an untrusted archive first).

    Raises:
        FileNotFoundError: no such file.
        InvalidFmuError: not a file, no or an unusable model description (a ValueError).
        UnsafeArchiveError: not a zip, corrupt, or refused by ``limits`` (a ValueError).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"FMU {str(path)!r} does not exist")
    if not path.is_file():
        raise InvalidFmuError("is not a file (an FMU is a zip file)")
    try:
        data = read_member(path, "modelDescription.xml", limits=limits)  # checks every entry
    except KeyError as exc:
        raise InvalidFmuError("no modelDescription.xml in the archive") from exc
    md = load_model_description(data, fmi_versions=FMI2_AND_3)
    ports = [_port(v) for v in md.modelVariables]
    source_files: tuple[str, ...] = ()
    sets = md.buildConfigurations[0].sourceFileSets if md.buildConfigurations else []
    if sets:
        source_files = tuple(sets[0].sourceFiles)
    elif _major(md.fmiVersion) == 3:
        source_files = _build_description_files(path, limits)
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
        parameters=tuple(p for p in ports if p.causality in ("parameter", "structuralParameter")),
        output_dependencies=deps,
        scheduled_execution=getattr(md, "scheduledExecution", None) is not None)


def _start_text(start: float | int | bool | str) -> str:
    if isinstance(start, bool):
        return "true" if start else "false"
    if isinstance(start, str):
        return repr(start)
    return f"{start:g}"


def _port_line(p: PortInfo) -> str:
    start = "" if p.start is None else f" = {_start_text(p.start)}"
    unit = f" [{p.unit}]" if p.unit else ""
    shape = f"[{', '.join(str(d) for d in p.shape)}]" if p.shape else ""
    return f"  {p.value_reference:>4}  {p.name}{shape}{unit}{start}  {p.description}"


def format_fmu_info(info: FmuInfo) -> str:
    """Human-readable text of :func:`inspect_fmu`'s result."""
    kinds = [k for k, on in (("Co-Simulation", info.co_simulation),
                             ("Model Exchange", info.model_exchange),
                             ("Scheduled Execution", info.scheduled_execution)) if on]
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
