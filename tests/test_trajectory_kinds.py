"""Every target-trajectory and formation kind is evaluated twice — numerically for niswarm's own
master (numpy/scipy, ``ScenarioSignals``) and symbolically for the base-station FMU (CasADi,
``niswarm.models.base_station_model``) — so the two must agree (issue 18 item 8; why they are
two definitions: docs/architecture.md, "Trajectory kinds").  Here, for every kind the scenario
format has, at every communication point of a run (and at every event time), to 1e-12.
tests/test_export_base_station.py checks the compiled FMU against the same numbers."""

from __future__ import annotations

import typing

import casadi as ca
import numpy as np
import pytest
from test_export_base_station import SCENARIO

from niswarm.orchestrator import ScenarioSignals, loads_scenario
from niswarm.orchestrator.export import base_station_of
from niswarm.orchestrator.scenario import Formation, Trajectory, scenario_topology

AXES = "xyz"


def _kinds(union: object) -> set[str]:
    members = typing.get_args(typing.get_args(union)[0])  # Annotated[Union[...], discriminator]
    return {typing.get_args(cls.model_fields["kind"].annotation)[0] for cls in members}


def test_the_run_below_covers_every_kind() -> None:
    targets = {t["trajectory"]["kind"] for t in SCENARIO["targets"]}
    formations = {g["formation"]["kind"] for g in SCENARIO["groups"]}
    assert targets == _kinds(Trajectory) == {"static", "static-then-velocity", "waypoints", "circle", "lissajous"}
    assert formations == _kinds(Formation) == {"circle", "constant", "piecewise"}


@pytest.fixture(scope="module")
def evaluations() -> tuple[np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(times, numpy's, CasADi's) r and h per name, at every point t_k = t0 + k h of the run."""
    scenario = loads_scenario(SCENARIO).scenario
    sim = scenario.simulation
    n = round(sim.duration / sim.communication_step)
    t = sim.start_time + np.arange(n + 1) * sim.communication_step
    signals = ScenarioSignals.from_scenario(scenario)
    topo = scenario_topology(scenario)
    agents = [a for g in scenario.groups for a in g.agents]  # ScenarioSignals' formation order
    numeric = {f"{name}.r": signals.targets(t)[:, k] for k, name in enumerate(topo.targets)}
    numeric |= {f"{name}.h": signals.formation(t)[:, i] for i, name in enumerate(agents)}
    model = base_station_of(scenario)
    p = ca.DM([v.start for v in model.parameters])
    u = ca.DM.zeros(len(model.inputs))
    rows = model.output.map(t.size)(ca.DM(t).T, ca.repmat(u, 1, t.size), ca.repmat(p, 1, t.size))
    out = np.asarray(rows).T  # (n + 1, outputs)
    index = {v.name: j for j, v in enumerate(model.outputs)}
    symbolic = {key: out[:, [index[f"{key}.{a}"] for a in AXES]] for key in numeric}
    return t, numeric, symbolic


@pytest.mark.parametrize("key", [f"{t['name']}.r" for t in SCENARIO["targets"]]
                         + [f"{a}.h" for g in SCENARIO["groups"] for a in g["agents"]])
def test_numpy_and_casadi_agree_over_a_run(key: str, evaluations: tuple) -> None:
    t, numeric, symbolic = evaluations
    assert t.size == 1201 and {2.0, 3.0, 4.0, 5.0, 8.0, 10.0} <= set(np.round(t, 12))  # events on points
    assert np.isfinite(numeric[key]).all()
    np.testing.assert_allclose(symbolic[key], numeric[key], rtol=0, atol=1e-12)
    assert np.ptp(numeric[key], axis=0).max() > 0 or key.startswith(("T1", "a4", "a5"))  # it moves
