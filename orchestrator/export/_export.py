"""``export_scenario``: a scenario to SSP, OSP and/or a container FMU in one folder.

The folder is written like a run directory: into a staging folder beside it, then
published with one rename (``niswarm.orchestrator.results.StagedRun``), so a failed or
interrupted export leaves the previous export (or nothing), never part of one.  Its marker
is ``export.json`` (what was exported, by which niswarm, which files): an existing ``out``
must be empty or hold one.
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from niswarm.models import PlantKind

from ..results import StagedRun, write_json
from ..scenario import LoadedScenario, load_scenario, with_plant
from ._container import write_container
from ._osp import write_osp
from ._ssp import write_ssp
from ._system import ExportedSystem, ExportRefused, build_system, unexportable
from ._xml import GENERATION_TOOL

__all__ = ["EXPORT_MARKER", "ExportFormat", "ExportResult", "export_scenario"]

EXPORT_MARKER = "export.json"


class ExportFormat(enum.StrEnum):
    SSP = "ssp"
    OSP = "osp"
    CONTAINER = "container"


@dataclass(frozen=True, slots=True)
class ExportResult:
    """What was written: the system, the ``.ssp``, the ``OspSystemStructure.xml`` and the
    container ``.fmu`` (None for a format not asked for), and the FMUs folder."""

    system: ExportedSystem
    ssp: Path | None
    osp: Path | None
    container: Path | None
    fmu_dir: Path


def export_scenario(scenario: LoadedScenario | str | Path, *, out_dir: Path | str,
                    formats: Iterable[ExportFormat] = tuple(ExportFormat),
                    plant: PlantKind | None = None, fmi: int | None = None) -> ExportResult:
    """Build every FMU of ``scenario`` (the base station too) and write the formats asked.

    Args:
        scenario: a loaded scenario or the path of a scenario file.
        out_dir: the export folder, published whole: ``fmus/`` (the built FMUs),
            ``<name>.ssp``, ``osp/`` (``OspSystemStructure.xml`` and the FMUs),
            ``<name>_container.fmu``, ``export.json`` (what is there).
        formats: which of SSP, OSP, container (default: all).
        plant: export every built-in plant as this kind instead.
        fmi: build niswarm's FMUs (base station included) and the container as FMI 2.0 or
            3.0 (default: the scenario's ``simulation.fmi``).  libcosim reads no FMI 3.0,
            so the OSP format is refused with FMI 3.0 FMUs.

    Returns:
        An :class:`ExportResult`.

    Raises:
        ExportRefused: when the scenario uses features the FMUs cannot carry.
        niswarm.orchestrator.results.RunFolderError: when ``out_dir`` is a file or a
            non-empty folder without ``export.json`` (an export replaces its folder whole).
        ScenarioError: when ``scenario`` is a path to an invalid file.
        niswarm.fmus.FmuBuildError: when an FMU cannot be built.
    """
    loaded = scenario if isinstance(scenario, LoadedScenario) else load_scenario(scenario)
    if plant is not None:
        loaded = LoadedScenario(with_plant(loaded.scenario, plant), loaded.source, loaded.text)
    wanted = {ExportFormat(f) for f in formats}
    fmi = loaded.scenario.simulation.fmi if fmi is None else fmi
    reasons = unexportable(loaded.scenario)
    if fmi == 3 and ExportFormat.OSP in wanted:
        reasons.append(_NO_OSP)
    if reasons:  # before anything is built or written
        raise ExportRefused(reasons)
    with StagedRun(Path(out_dir), marker=EXPORT_MARKER) as stage:
        result = _write(loaded, stage.path, wanted, fmi)
        write_json(stage.path / EXPORT_MARKER, _manifest(result, stage.path))
        stage.publish()
    return _relocated(result, stage.path, stage.out)


_NO_OSP = ("osp: libcosim (the tool that reads OspSystemStructure.xml) loads no FMI 3.0 FMU "
           "(libcosim issue 741): export FMI 3.0 as ssp and/or container, or OSP with --fmi 2")


def _write(loaded: LoadedScenario, out: Path, wanted: set[ExportFormat], fmi: int) -> ExportResult:
    fmu_dir = out / "fmus"
    system = build_system(loaded, fmu_dir, fmi)  # unexportable: checked by export_scenario
    if ExportFormat.OSP in wanted and (third := system.fmi3_fmus()):
        raise ExportRefused([f"{_NO_OSP}; FMI 3.0: {', '.join(sorted(f.name for f in third))}"])
    name = system.name
    return ExportResult(
        system=system,
        ssp=write_ssp(system, out / f"{name}.ssp") if ExportFormat.SSP in wanted else None,
        osp=write_osp(system, out / "osp") if ExportFormat.OSP in wanted else None,
        container=(write_container(system, out / f"{name}_container.fmu")
                   if ExportFormat.CONTAINER in wanted else None),
        fmu_dir=fmu_dir)


def _manifest(result: ExportResult, root: Path) -> dict[str, object]:
    def rel(path: Path | None) -> str | None:
        return None if path is None else path.relative_to(root).as_posix()

    system = result.system
    return {"scenario": system.name, "generation_tool": GENERATION_TOOL,
            "ssp": rel(result.ssp), "osp": rel(result.osp), "container": rel(result.container),
            "fmus": sorted(p.name for p in result.fmu_dir.iterdir()),
            "instances": [{"name": i.name, "fmu": i.fmu.name, "role": str(i.role)}
                          for i in system.instances],
            "fmi": system.fmi, "connections": len(system.connections),
            "communication_step": system.step,
            "start_time": system.start_time, "stop_time": system.stop_time}


def _moved(path: Path | None, old: Path, new: Path) -> Path | None:
    if path is None or not path.is_relative_to(old):
        return path
    return new / path.relative_to(old)


def _relocated(result: ExportResult, old: Path, new: Path) -> ExportResult:
    """``result`` with every path inside the staging folder ``old`` moved to ``new`` (a
    third-party FMU outside it keeps its own path)."""
    system = dataclasses.replace(result.system, instances=tuple(
        dataclasses.replace(i, fmu=_moved(i.fmu, old, new)) for i in result.system.instances))
    return ExportResult(system=system, ssp=_moved(result.ssp, old, new),
                        osp=_moved(result.osp, old, new),
                        container=_moved(result.container, old, new),
                        fmu_dir=_moved(result.fmu_dir, old, new))
