"""``export_scenario``: a scenario to SSP, OSP and/or a container FMU in one folder."""

from __future__ import annotations

import enum
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from niswarm.models import PlantKind

from ..scenario import LoadedScenario, load_scenario, with_plant
from ._container import write_container
from ._osp import write_osp
from ._ssp import write_ssp
from ._system import ExportedSystem, exported_system

__all__ = ["ExportFormat", "ExportResult", "export_scenario"]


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
                    plant: PlantKind | None = None) -> ExportResult:
    """Build every FMU of ``scenario`` (the base station too) and write the formats asked.

    Args:
        scenario: a loaded scenario or the path of a scenario file.
        out_dir: the export folder: ``fmus/`` (the built FMUs), ``<name>.ssp``,
            ``osp/`` (``OspSystemStructure.xml`` and the FMUs), ``<name>_container.fmu``.
        formats: which of SSP, OSP, container (default: all).
        plant: export every built-in plant as this kind instead.

    Returns:
        An :class:`ExportResult`.

    Raises:
        ExportRefused: when the scenario uses features the FMUs cannot carry.
        ScenarioError: when ``scenario`` is a path to an invalid file.
        niswarm.fmus.FmuBuildError: when an FMU cannot be built.
    """
    loaded = scenario if isinstance(scenario, LoadedScenario) else load_scenario(scenario)
    if plant is not None:
        loaded = LoadedScenario(with_plant(loaded.scenario, plant), loaded.source, loaded.text)
    out = Path(out_dir)
    wanted = {ExportFormat(f) for f in formats}
    fmu_dir = out / "fmus"
    system = exported_system(loaded, fmu_dir)
    name = system.name
    return ExportResult(
        system=system,
        ssp=write_ssp(system, out / f"{name}.ssp") if ExportFormat.SSP in wanted else None,
        osp=write_osp(system, out / "osp") if ExportFormat.OSP in wanted else None,
        container=(write_container(system, out / f"{name}_container.fmu")
                   if ExportFormat.CONTAINER in wanted else None),
        fmu_dir=fmu_dir)
