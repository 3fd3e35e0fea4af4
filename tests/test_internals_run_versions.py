"""run.json's versions: the package metadata is read once per process (issue 22: ≈ 6 ms a
run, a few per cent of a short sweep case), and every run gets its own dict."""

from __future__ import annotations

from importlib import metadata

from niswarm.orchestrator import _run


def test_metadata_read_once_for_many_runs(monkeypatch) -> None:
    calls: list[str] = []
    real = metadata.version

    def counting(dist: str) -> str:
        calls.append(dist)
        return real(dist)

    monkeypatch.setattr(_run.metadata, "version", counting)
    _run._installed_versions.cache_clear()
    try:
        first = _run._versions()
        first["numpy"] = "edited by a caller"
        second = _run._versions()
    finally:
        _run._installed_versions.cache_clear()
    assert calls == ["niswarm", "fmpy", "casadi", "numpy", "scipy"]  # once each, for both runs
    assert second["numpy"] == real("numpy")  # a caller's edit does not reach the next run
    assert set(second) == {"python", "niswarm", "fmpy", "casadi", "numpy", "scipy"}
