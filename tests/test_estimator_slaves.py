"""The on-board estimator is a slave role: a third FMU per agent, stepped by the master.

* The estimators appear in ``Execution.slaves`` (per agent: controller, plant, estimator)
  and their FMU's sha256 in ``run.json["fmus"]``.
* The hand-over (``OnboardEstimator``) runs in C: the C loop (per point, in blocks, on two
  threads, both algorithms) gives every recorded array, every measured position and the
  estimator statistics bit for bit as the Python reference path, also on a run the
  divergence guard stops (the C loop has begun the failing point for some agents).
* Out of process (``FmuProcess.OUT``) the estimators give the in-process run bit for bit
  (either ``estimator.prediction``).
* A failing estimator FMU gives a ``failed:`` status naming ``<agent>.estimator``, the same
  on every path.
"""

from __future__ import annotations

import dataclasses
import hashlib
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hostile_fmus import Fault, build_hostile_fmu
from run_helpers import SCENARIOS, MeasuredEveryPoint, MeasuredPositions, same_run

from niswarm.models import IMU_KALMAN_INPUTS
from niswarm.orchestrator import (
    AlgorithmKind,
    Execution,
    LoopPath,
    SystemStructure,
    algorithm_for,
    build_scenario_fmus,
    loads_scenario,
    run_scenario,
)
from niswarm.orchestrator.master import FmuChoice, Recorder
from niswarm.orchestrator.scenario import FmuProcess
from niswarm.orchestrator.stages import BuildContext, OnboardEstimator, build_stages

_FIELDS = ("t", "y", "e", "xi", "u", "r", "h", "c", "q", "thrust")


def _data(duration: float = 3.0, **simulation: float) -> dict:
    """Exp 1 with quadcopters, noisy fixes every 2nd step and the on-board estimator, whose
    gate (d^2 < 3, chi^2 with 3 dof: P = 0.39) rejects many of them."""
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data["simulation"] |= {"duration": duration, **simulation}
    data["plant"] = {"model": "quadcopter"}
    data["measurement"] = {"position_noise_std": 0.05, "fix_every": 2}
    data["estimator"] = {"kind": "imu-kalman", "gate": 3.0}
    return data


_Measured, _EveryPoint = MeasuredPositions, MeasuredEveryPoint


_same = same_run


@pytest.mark.parametrize("delay", [0, 1])
@pytest.mark.parametrize("algorithm", [AlgorithmKind.SEQUENTIAL, AlgorithmKind.JACOBI])
def test_the_hand_over_runs_in_c_bit_identical(algorithm: AlgorithmKind, delay: int) -> None:
    """Noise, the estimator (and the uplink latency after it, whose kernel follows)."""
    data = _data()
    data["measurement"]["delay_steps"] = delay
    sc = loads_scenario(data)
    probes = [_Measured(), _Measured(), _EveryPoint(), _Measured()]
    ref = run_scenario(sc, algorithm=algorithm, loop=LoopPath.PYTHON, observers=[probes[0]])
    runs = [run_scenario(sc, algorithm=algorithm, observers=[probes[1]]),
            run_scenario(sc, algorithm=algorithm, observers=[probes[2]]),
            run_scenario(sc, algorithm=algorithm, threads=2, observers=[probes[3]])]
    assert [(r.run_info["loop_path"], r.run_info["threads"]) for r in runs] == [
        ("c-block", 1), ("c-per-point", 1), ("c-block", 2)]
    assert ref.completed and ref.run_info["loop_path_reasons"] == ["requested"]
    stats = ref.metrics["estimator"]
    assert stats["fixes"] == 4 * 151  # points 0, 2, .., 300 for 4 agents
    assert 0.2 * stats["fixes"] < stats["rejected"] < 0.8 * stats["fixes"]  # the gate acts
    for run, probe in zip(runs, probes[1:]):
        _same(ref, run)
        assert np.array_equal(np.array(probe.rows), np.array(probes[0].rows))
    # the estimate is what the agents report: neither the true nor the noisy positions
    plain = dict(data)
    del plain["estimator"]
    noisy = _Measured()
    run_scenario(loads_scenario(plain), algorithm=algorithm, observers=[noisy])
    assert not np.array_equal(np.array(noisy.rows), np.array(probes[0].rows))
    assert not np.array_equal(ref.recording.y, np.array(probes[0].rows)[:, :, :3])


@pytest.mark.parametrize("algorithm", [AlgorithmKind.SEQUENTIAL, AlgorithmKind.JACOBI])
def test_a_run_the_guard_stops_counts_the_same_fixes_in_c(algorithm: AlgorithmKind) -> None:
    """cf4 leaves the 1.05 m bound first: the one-thread C loop has handed point k over
    to cf1..cf3's estimators when it meets cf4's position (and the other thread its
    agents); the counts of that point are undone, as the reference path never gets there."""
    sc = loads_scenario(_data(position_bound=1.05))
    ref = run_scenario(sc, algorithm=algorithm, loop=LoopPath.PYTHON)
    assert str(ref.status).startswith("failed: cf4 diverged")
    for kw in ({}, {"threads": 2}):
        fast = run_scenario(sc, algorithm=algorithm, **kw)
        assert fast.run_info["loop_path"] == "c-block"
        _same(ref, fast)


def _structure(tmp_path: Path, data: dict, **estimator: object) -> SystemStructure:
    """The structure of ``data`` with our FMUs; each agent's estimator FmuChoice changed by
    ``estimator`` (dataclasses.replace)."""
    loaded = loads_scenario(data)
    fmus = build_scenario_fmus(loaded.scenario, tmp_path / "fmus")
    s = SystemStructure.build(loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
                              controller_fmu=fmus.controller.path,
                              estimator_fmu=fmus.estimator.path if fmus.estimator else None)
    if not estimator:
        return s
    agents = tuple(dataclasses.replace(a, estimator=dataclasses.replace(a.estimator, **estimator))
                   for a in s.agents)
    return dataclasses.replace(s, agents=agents)


def _execute(tmp_path: Path, structure: SystemStructure, *, loop: LoopPath | None = None,
             algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL) -> tuple[Execution, Recorder]:
    """Run ``structure`` (its stages built by the registry); ``ex.status``: its status."""
    stages = build_stages(BuildContext(structure.scenario, structure, tmp_path / "stages"))
    recorder = Recorder()
    work = tmp_path / f"work-{len(list(tmp_path.glob('work-*')))}"
    work.mkdir()
    ex = Execution(structure, workdir=work, observers=[recorder], stages=stages, loop=loop,
                   algorithm=algorithm_for(algorithm))
    ex.status = ex.run()
    return ex, recorder


def test_the_estimators_are_slaves_of_the_execution(tmp_path: Path) -> None:
    structure = _structure(tmp_path, _data(0.1))
    assert [r for r, _ in structure.agents[0].roles()] == ["controller", "plant", "estimator"]
    choice = structure.agents[0].estimator
    assert isinstance(choice, FmuChoice) and choice.process is FmuProcess.IN  # ours, in process
    assert choice.parameters["init_pos.x"] == structure.scenario.agents[0].position[0]
    stages = build_stages(BuildContext(structure.scenario, structure, tmp_path / "stages"))
    assert [type(st) for st in stages if getattr(st, "role", None)] == [OnboardEstimator]
    (tmp_path / "work").mkdir()
    ex = Execution(structure, workdir=tmp_path / "work", stages=stages)
    try:
        ex.instantiate()
        names = [s.name for s in ex.slaves]
        assert names[:6] == ["cf1.controller", "cf1.plant", "cf1.estimator",
                             "cf2.controller", "cf2.plant", "cf2.estimator"]
        assert len(names) == 12
        assert [s.name for s in ex.role_slaves("estimator")] == [f"cf{i}.estimator" for i in range(1, 5)]
        assert ex.plan.path is LoopPath.C_BLOCK
    finally:
        ex.free()
    with pytest.raises(ValueError, match="needs the estimator FMU"):
        SystemStructure.build(loads_scenario(_data(0.1)),
                              plant_fmus={a.plant.path.stem: a.plant.path for a in structure.agents},
                              controller_fmu=structure.agents[0].controller.path)
    # run.json names the estimator FMU with its sha256
    result = run_scenario(loads_scenario(_data(0.1)), out_dir=tmp_path / "run")
    (path, sha), = ((p, h) for p, h in result.run_info["fmus"].items() if "imu_kalman" in p)
    assert hashlib.sha256(Path(path).read_bytes()).hexdigest() == sha


@pytest.mark.parametrize(("algorithm", "prediction"), [(AlgorithmKind.SEQUENTIAL, "held"),
                                                      (AlgorithmKind.JACOBI, "held"),
                                                      (AlgorithmKind.SEQUENTIAL, "interval")])
def test_out_of_process_estimators_give_the_in_process_run(tmp_path: Path, algorithm: AlgorithmKind,
                                                           prediction: str) -> None:
    data = _data(1.0)
    data["estimator"]["prediction"] = prediction
    inside, rec_in = _execute(tmp_path, _structure(tmp_path, data), algorithm=algorithm)
    outside, rec_out = _execute(tmp_path, _structure(tmp_path, data, process=FmuProcess.OUT),
                                algorithm=algorithm)
    assert inside.loop_path is LoopPath.C_BLOCK
    assert outside.plan.reasons == ("out-of-process FMUs are called from Python (cf1.estimator, "
                                    "cf2.estimator, cf3.estimator, cf4.estimator)",)
    a, b = rec_in.recording(), rec_out.recording()
    assert a.n == b.n == 101
    for name in _FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None) and (x is None or np.array_equal(x, y)), name
    stats = [next(st for st in ex.stages if isinstance(st, OnboardEstimator)).statistics.summary()
             for ex in (inside, outside)]
    assert stats[0] == stats[1] and stats[0]["fixes"] == 4 * 51


def _hostile(tmp_path: Path, fault: Fault, *, fail_set: bool = False) -> dict[str, object]:
    """The hostile FMU (tests/hostile_fmus.py) as every agent's estimator: its inputs mapped
    onto variables it has (pos.* reads back the fix written last: an estimator that
    reports the fix), with ``fault`` in fmi2DoStep from t = 0.2 s; ``fail_set``: an input
    mapped onto an output, which fmi2SetReal refuses."""
    fmu = build_hostile_fmu(tmp_path / "hostile")
    ports = dict(zip(IMU_KALMAN_INPUTS[:7], ("a_cmd.x", "a_cmd.y", "a_cmd.z", "init_vel.x",
                                             "init_vel.y", "init_vel.z", "init_vel.x")))
    ports |= {"fix.x": "init_pos.x", "fix.y": "init_pos.y", "fix.z": "init_pos.z",
              "fix.valid": "pos.x" if fail_set else "a_cmd.x", "fix.accepted": "init_vel.x"}
    return {"path": fmu, "ports": ports, "parameters": {"fault": int(fault), "fault_time": 0.2}}


@pytest.mark.parametrize("algorithm", [AlgorithmKind.SEQUENTIAL, AlgorithmKind.JACOBI])
def test_a_failing_estimator_names_its_instance(tmp_path: Path, algorithm: AlgorithmKind) -> None:
    data = _data(1.0)
    cases = (
        (_structure(tmp_path, data, **_hostile(tmp_path, Fault.ERROR)),
         "cf1.estimator: fmi2DoStep failed at t = 0.2 s: status Error", "c-block"),
        (_structure(tmp_path, data, **_hostile(tmp_path, Fault.NONE, fail_set=True)),
         "cf1.estimator: fmi2SetReal failed at t = 0 s: status Error", "c-block"),
        (_structure(tmp_path, data, process=FmuProcess.OUT, **_hostile(tmp_path, Fault.SEGFAULT)),
         "cf1.estimator crashed (signal 11) at t = 0.2 s in fmi2DoStep", "python"))
    for structure, start, path in cases:
        got = []
        for loop in (LoopPath.PYTHON, None):
            ex, rec = _execute(tmp_path, structure, loop=loop, algorithm=algorithm)
            got.append((str(ex.status), rec.recording().n))
        assert ex.loop_path.value == path
        assert got[0] == got[1], got
        assert got[0][0].startswith(f"failed: {start}"), got[0][0]


def test_a_structure_without_estimators_refuses_the_hand_over(tmp_path: Path) -> None:
    data = _data(0.1)
    del data["estimator"]
    structure = _structure(tmp_path, data)
    (tmp_path / "work").mkdir()
    ex = Execution(structure, workdir=tmp_path / "work",
                   stages=[OnboardEstimator(names=structure.agent_names)])
    with pytest.raises(ValueError, match="hands over to the 'estimator' slaves, but 0 of 4"):
        ex.run()
