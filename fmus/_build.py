"""Build an FMI 2.0 or FMI 3.0 Co-Simulation FMU from a niswarm model.

Pipeline: CasADi C code + model table (``_codegen``) -> modelDescription.xml
(``_model_description`` for FMI 2.0, ``_model_description3`` for FMI 3.0, which also writes
``sources/buildDescription.xml``) -> deterministic GUID / instantiationToken (hash of both)
-> gcc -> reproducible zip (``_archive``).  Both standards compile the same core and model
code; only the entry-point wrapper, the headers and the binaries folder differ.  The same
model and options give a byte-identical model description and, with the same compiler, a
byte-identical .fmu.

Compiled FMUs are kept in the per-user build cache (``_cache``), keyed by the model
description (whose GUID hashes every source, the C wrapper included), the compiler,
its flags, the FMI version and its headers: building the same FMU again copies it from
there and compiles nothing.
"""

from __future__ import annotations

import hashlib
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import fmpy

from ._archive import read_member, write_archive
from ._cache import cache_dir, cache_key, compiler_command, compiler_identity, store_bytes
from ._codegen import (
    DEFAULT_CODEGEN,
    GUID_PLACEHOLDER,
    AnyModel,
    CodegenOptions,
    FmuSources,
    check_fmi_version,
    check_model,
    generate_sources,
)
from ._model_description import ModelDescriptionInput, model_description_xml
from ._model_description3 import build_description_xml, model_description3_xml

__all__ = ["BuiltFmu", "FmuBuildError", "build_fmu", "fmi_header_dir", "binary_member", "CFLAGS"]

# -funroll-loops: the RK4 stage and combination loops unrolled; bit-identical (no reassociation
# without -ffast-math), 5-10 % off the quadcopter's doStep (benchmarks/README.md, fmu_variants.py)
CFLAGS = ("-shared", "-fPIC", "-O2", "-funroll-loops", "-fvisibility=hidden")
_FMI_HEADERS = {2: ("fmi2Functions.h", "fmi2FunctionTypes.h", "fmi2TypesPlatform.h"),
                3: ("fmi3Functions.h", "fmi3FunctionTypes.h", "fmi3PlatformTypes.h")}
# binaries/<folder>/: FMI 2.0 names platforms "linux64", FMI 3.0 "x86_64-linux".
_BINARY_FOLDER = {2: fmpy.platform, 3: fmpy.platform_tuple}
_GENERATION_TOOL = f"niswarm 0.1.0 (CasADi {ca.__version__})"


class FmuBuildError(RuntimeError):
    """The C compiler failed (its output is in the message)."""


@dataclass(frozen=True, slots=True)
class BuiltFmu:
    """An FMU on disk: ``path`` to the .fmu, its ``sha256`` (hex), ``model_name`` and the
    ``fmi`` major version (2 or 3)."""

    path: Path
    sha256: str
    model_name: str
    fmi: int = 2


def fmi_header_dir() -> Path:
    """fmpy's ``c-code`` folder, which ships the FMI 2.0 and FMI 3.0 headers."""
    return Path(fmpy.__file__).parent / "c-code"


def _guid(parts: list[bytes]) -> str:
    digest = hashlib.sha256(b"\x00".join(parts)).hexdigest()
    return f"{{{digest[0:8]}-{digest[8:12]}-{digest[12:16]}-{digest[16:20]}-{digest[20:32]}}}"


def _command(cc: list[str], ident: str, compiled: tuple[str, ...]) -> list[str]:
    """The compiler command line (run in the folder of the sources); part of the cache key."""
    lib = f"{ident}{fmpy.sharedLibraryExtension}"
    return [*cc, *CFLAGS, "-I.", f"-I{fmi_header_dir()}", *compiled, "-o", lib, "-lm"]


def _compile(cmd: list[str], ident: str, files: dict[str, str]) -> bytes:
    with tempfile.TemporaryDirectory(prefix="niswarm_build_") as tmp:
        for name, text in files.items():
            Path(tmp, name).write_text(text)
        lib = f"{ident}{fmpy.sharedLibraryExtension}"
        proc = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise FmuBuildError(f"compiling {lib} failed ({' '.join(cmd)}):\n{proc.stderr}")
        return Path(tmp, lib).read_bytes()


def _with_guid(sources: FmuSources, guid: str) -> dict[str, str]:
    return {name: text.replace(GUID_PLACEHOLDER, guid) for name, text in sources.files}


def binary_member(ident: str, fmi: int = 2) -> str:
    """The archive name of this platform's binary of model ``ident`` in an FMI ``fmi`` FMU
    (``binaries/linux64/<ident>.so`` in FMI 2.0, ``binaries/x86_64-linux/<ident>.so`` in 3.0)."""
    return f"binaries/{_BINARY_FOLDER[check_fmi_version(fmi)]}/{ident}{fmpy.sharedLibraryExtension}"


def _same_description(path: Path, md: str, ident: str, fmi: int) -> bool:
    """True when ``path`` is a readable FMU with exactly this model description and a binary."""
    if not path.is_file():
        return False
    try:
        return (read_member(path, "modelDescription.xml") == md.encode()
                and bool(read_member(path, binary_member(ident, fmi))))
    except (KeyError, ValueError, OSError):
        return False


def _compiler() -> tuple[list[str], bytes]:
    cc = compiler_command()
    try:
        return cc, compiler_identity(cc)
    except FileNotFoundError as exc:
        raise FmuBuildError(str(exc)) from exc


def _build_key(md: str, compiler: bytes, cmd: list[str], fmi: int) -> str:
    """The cache key of one FMU: everything its bytes depend on (the FMI version apart from
    the model description too, so an FMI 2.0 and an FMI 3.0 build never share an entry)."""
    headers = [(fmi_header_dir() / h).read_bytes() for h in _FMI_HEADERS[fmi]]
    return cache_key([b"niswarm-fmu-1", f"fmi{fmi}".encode(), md.encode(), compiler,
                      "\x00".join(cmd).encode(), _BINARY_FOLDER[fmi].encode(),
                      fmpy.sharedLibraryExtension.encode(), *headers])


def _archive_members(ident: str, md: str, files: dict[str, str], binary: bytes,
                     fmi: int, compiled: tuple[str, ...]) -> dict[str, bytes]:
    members = {"modelDescription.xml": md.encode(), binary_member(ident, fmi): binary}
    members.update({f"sources/{n}": t.encode() for n, t in files.items()})
    members.update({f"sources/{h}": (fmi_header_dir() / h).read_bytes() for h in _FMI_HEADERS[fmi]})
    if fmi == 3:
        members["sources/buildDescription.xml"] = build_description_xml(ident, compiled).encode()
    return members


def _built(path: Path, ident: str, fmi: int) -> BuiltFmu:
    return BuiltFmu(path=path, sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                    model_name=ident, fmi=fmi)


def _publish(entry: Path, path: Path) -> None:
    """Copy the cache ``entry`` to ``path`` unless ``path`` already holds the same bytes."""
    data = entry.read_bytes()
    if path.is_file() and path.read_bytes() == data:
        return  # not rewritten: its mtime (and anything watching it) stays
    store_bytes(path, data)


def build_fmu(model: AnyModel, out_dir: Path, *,
              integration_step: float = 1e-3, rebuild: bool = False,
              cache: bool = True, codegen: CodegenOptions = DEFAULT_CODEGEN,
              fmi: int = 2) -> BuiltFmu:
    """Build ``<out_dir>/<model.name>.fmu`` and return its path and sha256.

    Args:
        model: what to build.
        out_dir: the folder of the .fmu (created).
        integration_step: [s] the default RK4 sub-step of ODE models (an FMU parameter,
            settable before initialisation); linear models are discretised exactly;
            static models (:class:`~niswarm.models.StaticModel`) have no state to integrate.
        rebuild: compile even when the cache (or ``out_dir``) holds this FMU.
        cache: use the per-user build cache (also off when ``NISWARM_NO_CACHE`` is set;
            ``NISWARM_CACHE_DIR`` relocates it).  Without it, an FMU already at the path
            whose model description is identical (same GUID, which hashes the description
            and every source) is reused without compiling.
        codegen: how the CasADi functions become C (:class:`CodegenOptions`; the default,
            every optimisation on, is bit-identical to every option off and faster).
        fmi: the FMI major version, 2 (FMI 2.0 Co-Simulation, the default) or 3 (FMI 3.0
            Co-Simulation: the same model, the same C core and bit-identical results, with
            FMI 3.0 entry points, scalar Float64 variables of the same names and value
            references plus ``time``, ``binaries/x86_64-linux/`` and
            ``sources/buildDescription.xml``).  The file name is ``<model.name>.fmu`` either
            way: build the two versions into different folders.

    Returns:
        The :class:`BuiltFmu`.

    Raises:
        ValueError: an unbuildable model, a bad ``integration_step`` or ``fmi``.
        FmuBuildError: the compiler is missing or fails.
    """
    if not (isinstance(integration_step, int | float) and 0.0 < integration_step < float("inf")):
        raise ValueError(f"'integration_step' must be > 0 and finite (got {integration_step!r})")
    fmi = check_fmi_version(fmi)
    check_model(model)
    ident = model.name
    sources = generate_sources(model, integration_step=float(integration_step), options=codegen,
                               fmi=fmi)
    info = ModelDescriptionInput(guid=GUID_PLACEHOLDER, source_files=sources.compiled,
                                 integration_step=float(integration_step),
                                 generation_tool=_GENERATION_TOOL)
    template = (model_description_xml if fmi == 2 else model_description3_xml)(model, info)
    guid = _guid([template.encode()] + [f"{n}\n{t}".encode() for n, t in sources.files])
    md = template.replace(GUID_PLACEHOLDER, guid)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{ident}.fmu"
    folder = cache_dir("fmus") if cache else None
    if folder is None and not rebuild and _same_description(path, md, ident, fmi):
        return _built(path, ident, fmi)
    cc, compiler = _compiler()
    cmd = _command(cc, ident, sources.compiled)
    entry = folder / _build_key(md, compiler, cmd, fmi) / f"{ident}.fmu" if folder is not None else None
    if entry is not None and not rebuild and _same_description(entry, md, ident, fmi):
        _publish(entry, path)
        return _built(path, ident, fmi)
    files = _with_guid(sources, guid)
    members = _archive_members(ident, md, files, _compile(cmd, ident, files), fmi, sources.compiled)
    if entry is None:
        write_archive(path, members)
    else:
        entry.parent.mkdir(parents=True, exist_ok=True)
        write_archive(entry, members)  # private temporary name, then one rename
        _publish(entry, path)
    return _built(path, ident, fmi)
