"""The theory memo of a sweep's plan (issue 22 item 5): a result is served only for exactly
the same inputs, and a validation, certificate or spectral radius computed with the memo is
the uncached one bit for bit; a plan checks the graph its cases share once."""

from __future__ import annotations

import copy
import json
import tomllib

import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.models import (
    TheoryMemo,
    check_assumptions,
    diagonal_blocks,
    spectral_radius_map,
)
from niswarm.orchestrator.scenario import (
    Scenario,
    ScenarioError,
    certify,
    loads_scenario,
    scenario_controller,
    scenario_topology,
)
from niswarm.orchestrator.sweep import _prepare, load_sweep, scenario_spectral_radius
from niswarm.orchestrator.sweep._plan import CaseFmus, FmuStore
from niswarm.orchestrator.sweep._prepare import plan_sweep


def _counting():
    calls: list[tuple] = []

    def f(*args, **kwargs):
        calls.append((args, kwargs))
        return len(calls)

    return f, calls


def test_memo_serves_only_exactly_equal_arguments():
    f, calls = _counting()
    memo = TheoryMemo(size=8)
    assert (memo(f, 1.0), memo(f, 1.0)) == (1, 1)  # computed once
    assert memo(f, 1) == 2  # an int is not the float
    assert (memo(f, 0.0), memo(f, -0.0)) == (3, 4)  # -0.0 == 0.0, but not the same input
    a = np.array([1.0, 2.0])
    b = a.copy()
    b[1] = np.nextafter(2.0, 3.0)  # one ulp apart
    assert (memo(f, a), memo(f, b), memo(f, a.copy())) == (5, 6, 5)
    assert memo(f, a.astype(np.float32)) == 7  # same values, other dtype
    assert (memo(f, x=1.0), memo(f, y=1.0), memo(f, x=1.0)) == (8, 9, 8)
    assert (memo.hits, memo.misses) == (3, 9)
    unkeyable = object()
    assert (memo(f, unkeyable), memo(f, unkeyable)) == (10, 11)  # no exact key: never served
    assert len(memo) == 8


def test_memo_keeps_the_last_entries_only():
    f, _ = _counting()
    memo = TheoryMemo(size=2)
    memo(f, 1.0), memo(f, 2.0), memo(f, 1.0), memo(f, 3.0)  # 2.0 is the least recently used
    assert len(memo) == 2 and memo(f, 1.0) == 1 and memo(f, 2.0) == 4
    with pytest.raises(ValueError, match="'size' must be an integer >= 1"):
        TheoryMemo(size=0)


def _exp1(**changes) -> dict:
    table = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    for path, value in changes.items():
        node = table
        *parents, last = path.split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return table


# sigma and motor_tau inside and outside the stable region, and a communication step the
# sampled loop does not survive (its problems then carry the certificate's figures)
CASES = [_exp1(), _exp1(**{"controller.sigma": 5.0}), _exp1(**{"controller.sigma": 400.0}),
         _exp1(**{"plant.parameters": {"motor_tau": 0.05}}),
         _exp1(**{"plant.parameters": {"motor_tau": 0.05}, "controller.sigma": 5.0}),
         _exp1(**{"simulation.communication_step": 0.2, "simulation.duration": 40.0}),
         _exp1(**{"seed": 7})]


def _verdict(table: dict, memo: TheoryMemo | None) -> object:
    try:
        return loads_scenario(copy.deepcopy(table), memo=memo).scenario
    except ScenarioError as exc:
        return [(p.path, p.message, p.kind) for p in exc.problems]


def test_validation_and_certificate_with_the_memo_equal_the_uncached_ones():
    """Every case validated (stability verdict included) and certified with one shared memo
    gives what each gives alone: the same record or the same problems word for word, and
    the same certificate JSON bit for bit (figures on and off)."""
    memo = TheoryMemo()
    unstable = 0
    for table in CASES:
        alone, shared = _verdict(table, None), _verdict(table, memo)
        assert shared == alone
        unstable += isinstance(alone, list)
        sc = Scenario.model_validate(copy.deepcopy(table))
        for figures in (False, True):
            assert (json.dumps(certify(sc, figures=figures, memo=memo).to_dict())
                    == json.dumps(certify(sc, figures=figures).to_dict()))
    assert unstable == 2  # sigma 400 and h = 0.2 s are refused, so both branches ran
    assert memo.hits > 0


def test_a_case_differing_in_one_input_is_not_served_from_the_memo():
    memo = TheoryMemo()
    base = Scenario.model_validate(_exp1())
    certify(base, figures=False, memo=memo)
    for changed in ({"controller.sigma": 20.0 + 2e-15}, {"plant.parameters": {"motor_tau": 0.0301}}):
        other = Scenario.model_validate(_exp1(**changed))
        hits = memo.hits
        served = certify(other, figures=False, memo=memo)
        assert json.dumps(served.to_dict()) == json.dumps(certify(other, figures=False).to_dict())
        assert json.dumps(served.to_dict()) != json.dumps(certify(base, figures=False).to_dict())
        # the graph's Assumptions and formation weights and the SNI test are shared (3 hits),
        # the certificate itself is computed again
        assert memo.hits - hits == 3 + ("plant.parameters" not in changed)


def test_spectral_radius_with_the_memo_is_the_diagonal_blocks_one():
    """The plan's radius (from the memo's Assumption report) equals the independent route:
    each L_ii's eigvalsh from diagonal_blocks into spectral_radius_map, bit for bit."""
    memo = TheoryMemo()
    for table in CASES + [tomllib.loads((SCENARIOS / "exp2.toml").read_text())]:
        sc = Scenario.model_validate(copy.deepcopy(table))
        topology = scenario_topology(sc)
        assert check_assumptions(topology).group_order is not None
        eigs = np.concatenate([np.linalg.eigvalsh(b) for b in diagonal_blocks(topology)])
        expected = float(spectral_radius_map(scenario_controller(sc), sigmas=[sc.controller.sigma],
                                             steps=[sc.simulation.communication_step],
                                             eigenvalues=eigs)[0, 0])
        assert scenario_spectral_radius(sc, memo) == expected == scenario_spectral_radius(sc)


def test_a_plan_checks_the_graph_its_cases_share_once(tmp_path, monkeypatch):
    """A 3-value sigma axis (3 distinct tables, one graph): Assumptions 1-3 computed once in
    the plan (was twice per table: validation and the radius), the radii as alone."""
    from niswarm.orchestrator.scenario import _theory
    from niswarm.orchestrator.sweep import _stability_map

    calls = []

    def counted(topology):
        calls.append(topology)
        return check_assumptions(topology)

    monkeypatch.setattr(_theory, "check_assumptions", counted)
    monkeypatch.setattr(_stability_map, "check_assumptions", counted)
    # nothing built: the plan's FMU store is not what this test is about
    monkeypatch.setattr(_prepare, "_build", lambda requests, sets, set_of, fmu_dir: FmuStore(
        tuple(CaseFmus(None, ()) for _ in set_of), {}))
    path = tmp_path / "s.toml"
    path.write_text(f"""
name = "memo"
seed = 1
scenario = "{SCENARIOS / 'exp1.toml'}"
[overrides]
"plant.model" = "double-integrator"
[[axes]]
path = "controller.sigma"
values = [5.0, 20.0, 30.0]
""")
    loaded = load_sweep(path)
    (tmp_path / "out").mkdir()
    plan = plan_sweep(loaded, tmp_path / "out")
    assert len(calls) == 1
    monkeypatch.undo()
    for k, sigma in enumerate((5.0, 20.0, 30.0)):
        alone = loads_scenario(_exp1(**{"plant.model": "double-integrator", "controller.sigma": sigma}),
                               allow_unstable=True).scenario
        assert plan.spectral_radius(k) == scenario_spectral_radius(alone)
    plan.discard()
