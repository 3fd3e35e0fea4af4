"""Internals: a changed C wrapper changes the GUID, so build_fmu never reuses a stale FMU."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from fmpy import read_model_description

from niswarm.fmus import _codegen, build_fmu
from niswarm.models import double_integrator_model


def test_a_changed_wrapper_source_invalidates_reuse(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "fmus"
    first = build_fmu(double_integrator_model(), out)
    guid = read_model_description(str(first.path)).guid
    assert build_fmu(double_integrator_model(), out).sha256 == first.sha256  # reused as is
    c_dir = tmp_path / "c"
    shutil.copytree(_codegen._C_DIR, c_dir)
    wrapper = c_dir / "niswarm_fmi2.c"
    wrapper.write_text(wrapper.read_text() + "\n/* a new revision of the wrapper */\n")
    monkeypatch.setattr(_codegen, "_C_DIR", c_dir)
    changed = build_fmu(double_integrator_model(), out)
    assert changed.sha256 != first.sha256
    assert read_model_description(str(changed.path)).guid != guid
    header = c_dir / "niswarm_model.h"
    header.write_text(header.read_text() + "\n/* and of the table's header */\n")
    assert build_fmu(double_integrator_model(), out).sha256 not in (first.sha256, changed.sha256)
