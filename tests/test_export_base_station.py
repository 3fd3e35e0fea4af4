"""The base-station FMU alone: xi, r and h against independent evaluations.

* xi = L_f (y - h) + L_tau r with L_f, L_tau from ``niswarm.models.laplacians`` and
  h(t), r(t) from the scenario's numpy/scipy signals (``ScenarioSignals``), for random
  positions and random times, every target kind and every formation kind, to 1e-12;
* ``fmpy`` validates the FMU with 0 problems;
* the declared output dependencies are exactly the graph's sparsity (xi_i on the
  positions of i and of the agents it listens to, r and h on nothing).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

from niswarm.fmus import build_fmu, extract_fmu
from niswarm.models import laplacians
from niswarm.orchestrator import ScenarioSignals, loads_scenario
from niswarm.orchestrator.export import base_station_of
from niswarm.orchestrator.scenario import scenario_topology

AXES = "xyz"

# Every target kind and every formation kind; links across groups with both signs.
SCENARIO = {
    "name": "every-signal", "seed": 0,
    "simulation": {"duration": 12.0, "communication_step": 0.01},
    "controller": {"sigma": 20.0, "transfer_function": {"num": [-1.0, -1.0], "den": [1.0, 10.0]}},
    "plant": {"model": "double-integrator"},
    "agents": [{"name": f"a{i}", "position": [0.1 * i, -0.2 * i, 0.5]} for i in range(1, 8)],
    "groups": [
        {"name": "G1", "agents": ["a1", "a2", "a3"],
         "formation": {"kind": "circle", "radius": [0.8, 0.9, 1.0], "angular_rate": 0.3,
                       "phases": [0.0, 2.0, 4.0], "z": 0.2}},
        {"name": "G2", "agents": ["a4", "a5"],
         "formation": {"kind": "constant", "offsets": [[0.5, 0.0, 0.1], [-0.5, 0.2, 0.0]]}},
        {"name": "G3", "agents": ["a6", "a7"],
         "formation": {"kind": "piecewise", "segments": [
             {"t_start": 0.0, "offsets": [[0.3, 0.0, 0.0], [-0.3, 0.0, 0.0]]},
             {"t_start": 4.0, "offsets": [[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]]},
             {"t_start": 8.0, "offsets": [[0.0, 0.0, 0.3], [0.0, 0.0, -0.3]]}]}},
    ],
    "targets": [
        {"name": "T1", "trajectory": {"kind": "static", "position": [1.0, 2.0, 1.0]}},
        {"name": "T2", "trajectory": {"kind": "static-then-velocity", "position": [0.0, 1.0, 1.0],
                                      "t_start": 3.0, "velocity": [0.1, -0.2, 0.05]}},
        {"name": "T3", "trajectory": {"kind": "waypoints", "times": [1.0, 3.0, 4.5, 8.0, 10.0],
                                      "positions": [[0, 0, 1], [1, 0.5, 1.2], [1.5, -1, 0.8],
                                                    [0.2, 0.3, 1.0], [-1, 0, 1.1]]}},
        {"name": "T4", "trajectory": {"kind": "circle", "centre": [0.0, 0.0, 1.0], "radius": 1.5,
                                      "angular_rate": 0.4, "phase": 0.3, "t_start": 2.0}},
        {"name": "T5", "trajectory": {"kind": "lissajous", "centre": [0.0, 0.0, 1.0],
                                      "amplitude": [1.0, 0.5, 0.2], "frequency": [0.3, 0.6, 0.9],
                                      "phase": [0.0, 0.5, 1.0], "t_start": 5.0}},
    ],
    "graph": {
        "edges": [{"between": ["a1", "a2"], "weight": 1.5}, {"between": ["a2", "a3"]},
                  {"between": ["a4", "a5"], "weight": 0.7}, {"between": ["a6", "a7"], "weight": 2.0}],
        "links": [{"source": "a1", "sink": "a4", "weight": 0.5},
                  {"source": "a2", "sink": "a4", "weight": -0.5},
                  {"source": "a3", "sink": "a6", "weight": -0.4},
                  {"source": "a1", "sink": "a6", "weight": 0.4}],
        "pins": [{"target": "T1", "agent": "a1", "gain": 1.0},
                 {"target": "T2", "agent": "a3", "gain": 0.5},
                 {"target": "T3", "agent": "a4", "gain": 1.2},
                 {"target": "T4", "agent": "a6", "gain": 1.0},
                 {"target": "T5", "agent": "a7", "gain": 0.8},
                 {"target": "T5", "agent": "a2", "gain": 0.3}],
    },
}


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    loaded = loads_scenario(SCENARIO)
    fmu = build_fmu(base_station_of(loaded.scenario), tmp_path_factory.mktemp("bs")).path
    return fmu, loaded.scenario


def _names(scenario: object) -> tuple[list[str], list[str]]:
    topo = scenario_topology(scenario)
    return list(topo.agents), list(topo.targets)


def test_fmpy_validates_the_base_station(built: tuple[Path, object]) -> None:
    assert validate_fmu(str(built[0])) == []


def test_output_dependencies_are_the_graph_sparsity(built: tuple[Path, object]) -> None:
    fmu, scenario = built
    agents, targets = _names(scenario)
    L_f = laplacians(scenario_topology(scenario)).L_f.toarray()
    md = fmpy.read_model_description(str(fmu))
    declared = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert len(declared) == 3 * len(agents) * 2 + 3 * len(targets)
    for i, a in enumerate(agents):
        for ax in AXES:
            want = sorted(f"{agents[j]}.pos.{ax}" for j in np.flatnonzero(L_f[i]))
            assert declared[f"{a}.xi.{ax}"] == want
            assert declared[f"{a}.h.{ax}"] == []
    for t in targets:
        assert all(declared[f"{t}.r.{ax}"] == [] for ax in AXES)


def test_xi_r_h_equal_the_independent_evaluation(built: tuple[Path, object], tmp_path: Path) -> None:
    fmu, scenario = built
    agents, targets = _names(scenario)
    m = len(agents)
    lap = laplacians(scenario_topology(scenario))
    signals = ScenarioSignals.from_scenario(scenario)
    md = fmpy.read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    pos = [vr[f"{a}.pos.{ax}"] for a in agents for ax in AXES]
    xi = [vr[f"{a}.xi.{ax}"] for a in agents for ax in AXES]
    hv = [vr[f"{a}.h.{ax}"] for a in agents for ax in AXES]
    rv = [vr[f"{t}.r.{ax}"] for t in targets for ax in AXES]
    slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu), str(tmp_path / "u")),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="bs")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    rng = np.random.default_rng(7)
    # Random times in [0, 12] (before, between and after every waypoint and event), and
    # the event times themselves; the FMU's time advances by variable steps.
    times = np.sort(np.concatenate([rng.uniform(0.0, 12.0, 60), [2.0, 3.0, 4.0, 5.0, 8.0, 10.0, 12.0]]))
    t_now, worst = 0.0, {"xi": 0.0, "r": 0.0, "h": 0.0}
    for t in times:
        if t > t_now:
            slave.doStep(currentCommunicationPoint=t_now, communicationStepSize=t - t_now)
            t_now = t
        y = rng.uniform(-3.0, 3.0, (m, 3))
        slave.setReal(pos, list(y.ravel()))
        h, r = signals.formation(np.array([t_now]))[0], signals.targets(np.array([t_now]))[0]
        want = lap.L_f @ (y - h) + lap.L_tau @ r
        for key, refs, ref in (("xi", xi, want), ("r", rv, r), ("h", hv, h)):
            got = np.array(slave.getReal(refs)).reshape(ref.shape)
            worst[key] = max(worst[key], float(np.abs(got - ref).max()))
    slave.terminate()
    slave.freeInstance()
    print("worst |FMU - reference|:", worst)
    assert max(worst.values()) <= 1e-12, worst


def test_sources_compile_with_all_warnings_and_fmpy_rebuilds_it(built: tuple[Path, object],
                                                                tmp_path: Path) -> None:
    # the same gate as the other FMUs (test_fmu_wrapper_checks.py): the static kind of the
    # wrapper and the base station's generated code compile under -Wall -Wextra -Wpedantic
    # -Werror, and `fmpy compile --warning-as-error` rebuilds the binary from sources/.
    fmu = built[0]
    unzip = extract_fmu(fmu, tmp_path / "src")
    md = fmpy.read_model_description(str(unzip))
    files = list(md.buildConfigurations[0].sourceFileSets[0].sourceFiles)
    proc = subprocess.run(["gcc", "-c", "-O2", "-fPIC", "-Wall", "-Wextra", "-Wpedantic",
                           "-Werror", "-I", str(unzip / "sources"),
                           *[str(unzip / "sources" / f) for f in files]],
                          cwd=tmp_path, capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    copy = tmp_path / fmu.name
    shutil.copy(fmu, copy)
    proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", "--all-warnings",
                           "--warning-as-error", str(copy)], capture_output=True, text=True,
                          check=False, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert validate_fmu(str(copy)) == []
