"""Internals of ``niswarm export`` (orchestrator/export): what it reads and checks, once."""

from __future__ import annotations

from pathlib import Path

import pytest
from run_helpers import SCENARIOS

from niswarm.orchestrator.export import export_scenario, unexportable


def test_an_export_reads_each_model_description_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """export_scenario (every format) parses each FMU's model description once (it parsed a
    plant's and the controller's 3 times, the base station's twice) and asks every feature
    whether it can be exported once: the builder's own reads of the FMUs it makes aside, the
    count is the number of distinct FMUs (3) and the writers' outputs are those the other tests
    check."""
    import fmpy
    import fmpy.model_description

    import niswarm.orchestrator.export._export as export_module
    import niswarm.orchestrator.export._system as system_module

    read, reads = fmpy.model_description.read_model_description, []
    asked = []

    def counted(filename: object, *args: object, **kwargs: object):  # noqa: ANN202
        reads.append(Path(str(filename)).name)
        return read(filename, *args, **kwargs)

    def refusals(scenario: object) -> list[str]:
        asked.append(scenario)
        return unexportable(scenario)

    monkeypatch.setattr(fmpy, "read_model_description", counted)
    monkeypatch.setattr(fmpy.model_description, "read_model_description", counted)
    monkeypatch.setattr(export_module, "unexportable", refusals)
    monkeypatch.setattr(system_module, "unexportable", refusals)
    result = export_scenario(SCENARIOS / "exp1.toml", out_dir=tmp_path / "out")
    assert sorted(reads) == ["base_station.fmu", "quadcopter.fmu", "sni_controller.fmu"]
    assert len(asked) == 1
    assert result.container is not None and result.ssp is not None and result.osp is not None
