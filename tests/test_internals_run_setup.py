"""A run's set-up does no work twice (issue 22): run.json's versions are read from the
package metadata once per process (≈ 6 ms a run, a few per cent of a short sweep case),
every run getting its own dict; a scenario its validation certified is not certified
again by ``run_scenario`` (the certificate is the cubic part of a large swarm's set-up),
one built by hand still is, and an unstable one is still refused."""

from __future__ import annotations

from importlib import metadata

import numpy as np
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


def _ring(n: int) -> dict:
    names = [f"a{i}" for i in range(n)]
    return {
        "name": f"ring{n}", "simulation": {"duration": 0.02, "communication_step": 0.01},
        "plant": {"model": "double-integrator"}, "outputs": {"csv": False},
        "controller": {"sigma": 20.0, "transfer_function": {"num": [-1.0, -1.0], "den": [1.0, 10.0]}},
        "agents": [{"name": a, "position": (float(i), 0.0, 1.0)} for i, a in enumerate(names)],
        "groups": [{"name": "A", "agents": names[:3],
                    "formation": {"kind": "constant", "offsets": [(0.0, 0.0, 0.0)] * 3}},
                   {"name": "B", "agents": names[3:],
                    "formation": {"kind": "constant", "offsets": [(0.0, 0.0, 0.0)] * (n - 3)}}],
        "targets": [{"name": "T1", "trajectory": {"kind": "static", "position": (0.0, 0.0, 1.0)}}],
        "graph": {"edges": [{"between": [names[i], names[i + 1]], "weight": 1.0 + 0.01 * i}
                            for i in range(n - 1) if i != 2],
                  "pins": [{"target": "T1", "agent": names[0], "gain": 1.0},
                           {"target": "T1", "agent": names[3], "gain": 0.5}]},
    }


def test_run_json_loop_is_dense_for_small_groups_and_sparse_for_large() -> None:
    """run.json["loop"]: the 3-agent group's L_ii as before (dense lists), the 297-agent
    group's as its non-zero entries (row-major); the plot's reader rebuilds exactly the
    dense block (equal to diagonal_blocks, the dense reference)."""
    from pathlib import Path

    from niswarm.models import PlantKind, diagonal_blocks
    from niswarm.orchestrator import SystemStructure
    from niswarm.viz._plots import loop_block

    loaded = loads_scenario(_ring(300), allow_unstable=True)
    structure = SystemStructure.build(loaded, plant_fmus={PlantKind.DOUBLE_INTEGRATOR: Path("p.fmu")},
                                      controller_fmu=Path("c.fmu"))
    loop = _run._loop(structure)
    small, large = loop["groups"]
    dense = diagonal_blocks(structure.topology)
    assert small["L_ii"] == dense[0].tolist() and "L_ii_sparse" not in small
    assert "L_ii" not in large and large["L_ii_sparse"]["size"] == 297 > _run.LOOP_DENSE_MAX_AGENTS
    entries = list(zip(large["L_ii_sparse"]["rows"], large["L_ii_sparse"]["cols"]))
    assert entries == sorted(entries) and len(entries) == 297 + 2 * 296  # diagonal + the path's edges
    for group, block in zip(loop["groups"], dense):
        assert np.array_equal(loop_block(group), block)
