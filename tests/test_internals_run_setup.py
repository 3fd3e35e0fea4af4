"""A run's set-up does no work twice (issue 22): run.json's versions are read from the
package metadata once per process (≈ 6 ms a run, a few per cent of a short sweep case),
every run getting its own dict; a scenario its validation certified is not certified
again by ``run_scenario`` (the certificate is the cubic part of a large swarm's set-up),
one built by hand still is, and an unstable one is still refused."""

from __future__ import annotations

from importlib import metadata

import pytest
from run_helpers import SCENARIOS

from niswarm.orchestrator import ScenarioError, _run, load_scenario, loads_scenario, run_scenario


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


def _counting_certificates(monkeypatch) -> list[int]:
    calls: list[int] = []
    real = _run.stability_problems
    monkeypatch.setattr(_run, "stability_problems", lambda sc: calls.append(1) or real(sc))
    return calls


def _short(text: str) -> str:
    return text.replace("duration = 40.0 ", "duration = 0.05 ")


def test_a_certified_scenario_is_not_certified_again(monkeypatch) -> None:
    text = _short((SCENARIOS / "exp1.toml").read_text())
    assert "duration = 0.05" in text
    calls = _counting_certificates(monkeypatch)
    loaded = loads_scenario(text, base_dir=SCENARIOS)
    assert loaded.certified == (None,)
    assert run_scenario(loaded).completed and calls == []  # validation's certificate counts
    assert run_scenario(loaded.scenario).completed and calls == [1]  # a bare record: once
    unchecked = loads_scenario(text, base_dir=SCENARIOS, allow_unstable=True)
    assert unchecked.certified == () and run_scenario(unchecked).completed and calls == [1, 1]
    assert load_scenario(SCENARIOS / "exp1.toml").certified == (None,)


def test_an_unstable_record_is_still_refused(monkeypatch) -> None:
    text = _short((SCENARIOS / "exp1.toml").read_text()).replace("sigma = 20.0", "sigma = 20000.0")
    assert "sigma = 20000.0" in text
    loaded = loads_scenario(text, base_dir=SCENARIOS, allow_unstable=True)
    calls = _counting_certificates(monkeypatch)
    with pytest.raises(ScenarioError, match="diverges"):
        run_scenario(loaded.scenario)
    assert calls == [1]
