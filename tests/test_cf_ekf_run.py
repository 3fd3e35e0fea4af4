"""``[estimator] kind = "crazyflie-ekf"`` in a run: the EKF slave, its hand-over and the plant
flying on its estimate.

* The C loop (per point, in blocks, on two threads) gives every recorded array, every
  measured position and the ``crazyflie_ekf`` metrics (its estimation error too) bit for
  bit as the Python reference path (Exp 1 on the crazyflie, 2 s); that error's position
  part equals the measured minus the recorded true positions.
* The agents report the EKF's estimate (not the true position) and the plants fly on it
  (``state_estimate`` = 1: the run differs from the one on the ideal state); without UWB
  slots yet (issue 21 item 1) the EKF dead-reckons on the IMU from the true start: within
  2 cm of the truth over the first 0.5 s (measured: 1.4 cm at 0.5 s, the worst agent; 25 cm
  after 2 s, the drag unseen by the flying-mode filter).
* Validation refuses the kind on another plant, naming the field; export refuses it once.
"""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from run_helpers import SCENARIOS, MeasuredEveryPoint, MeasuredPositions, same_run

from niswarm.orchestrator import AlgorithmKind, LoopPath, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import ScenarioError
from niswarm.orchestrator.stages import export_refusals


def _data(duration: float = 2.0) -> dict:
    data = tomllib.loads((SCENARIOS / "exp1_crazyflie.toml").read_text())
    data["simulation"] |= {"duration": duration}
    data["estimator"] = {"kind": "crazyflie-ekf"}
    return data


_Measured, _EveryPoint = MeasuredPositions, MeasuredEveryPoint


def test_c_paths_are_bit_identical_and_the_plants_fly_on_the_estimate() -> None:
    sc = loads_scenario(_data())
    probes = [_Measured(), _Measured(), _EveryPoint(), _Measured()]
    algorithm = AlgorithmKind.SEQUENTIAL
    ref = run_scenario(sc, algorithm=algorithm, loop=LoopPath.PYTHON, observers=[probes[0]])
    runs = [run_scenario(sc, algorithm=algorithm, observers=[probes[1]]),
            run_scenario(sc, algorithm=algorithm, observers=[probes[2]]),
            run_scenario(sc, algorithm=algorithm, threads=2, observers=[probes[3]])]
    assert ref.completed and ref.run_info["loop_path_reasons"] == ["requested"]
    assert [(r.run_info["loop_path"], r.run_info["threads"]) for r in runs] == [
        ("c-block", 1), ("c-per-point", 1), ("c-block", 2)]
    for run, probe in zip(runs, probes[1:]):
        same_run(ref, run)
        assert np.array_equal(np.array(probe.rows), np.array(probes[0].rows))
    assert ref.metrics["crazyflie_ekf"]["updates"] == 0  # no UWB slots measured yet
    measured, true = np.array(probes[0].rows)[:, :, :3], ref.recording.y
    error = np.abs(measured - true).max(axis=(1, 2))
    # the estimate, dead-reckoned from the true start: not the truth, close to it at first
    # (flying, the firmware's filter ignores acc.x/y, so the drag's deceleration is unseen)
    assert 0 < error[:51].max() < 0.02
    # the estimation error (same in every path, above): its position part against the
    # measured (estimated) minus the recorded true positions, per agent and over all
    norms = np.linalg.norm(measured - true, axis=2)  # (points, m)
    block = ref.metrics["crazyflie_ekf"]
    for i, agent in enumerate(block["agents"].values()):
        assert agent["error"]["points"] == len(norms)
        assert agent["error"]["max_norm_m"] == pytest.approx(norms[:, i].max(), rel=1e-12)
        assert agent["error"]["rms_norm_m"] == pytest.approx(np.sqrt(np.mean(norms[:, i] ** 2)), rel=1e-12)
    assert block["error"]["p95_norm_m"] == pytest.approx(np.percentile(norms, 95), rel=1e-12)
    assert 0 < block["error"]["att_rms_deg"] <= block["error"]["att_max_deg"] < 10
    ideal = dict(_data())
    del ideal["estimator"]
    other = run_scenario(loads_scenario(ideal), algorithm=algorithm)
    assert not np.array_equal(other.recording.y, ref.recording.y)  # est.* drive the controller
    assert np.max(np.abs(other.recording.y - ref.recording.y)[:51]) < 0.02


def test_other_plants_are_refused() -> None:
    data = _data()
    data["plant"] = {"model": "quadcopter"}
    with pytest.raises(ScenarioError, match="estimator.kind"):
        loads_scenario(data)


def test_a_run_the_guard_stops_sums_the_same_in_c() -> None:
    """An agent leaves a tight bound: the C loop (which has handed the failing point over to
    some agents' estimators, and written their est.*, when it meets the position) ends with
    the reference path's status, recording and metrics bit for bit.  (The sums' undo,
    CrazyflieEkfHandover._undo, only shows once UWB slots measure: all zero here.)"""
    data = _data()
    data["simulation"]["position_bound"] = 1.15  # cf1 and cf4 pass it near 0.7 s
    sc = loads_scenario(data)
    ref = run_scenario(sc, loop=LoopPath.PYTHON)
    assert str(ref.status).startswith("failed:") and "diverged" in str(ref.status)
    for kw in ({}, {"threads": 2}):
        fast = run_scenario(sc, **kw)
        assert fast.run_info["loop_path"] == "c-block"
        same_run(ref, fast)  # the error statistics too: only the points measured
    points = [a["error"]["points"] for a in ref.metrics["crazyflie_ekf"]["agents"].values()]
    assert sum(points) == ref.metrics["crazyflie_ekf"]["error"]["points"] and max(points) < 201


def test_export_refuses_it_once_by_name() -> None:
    reasons = export_refusals(loads_scenario(_data()).scenario)
    assert [r.split(" ")[0] for r in reasons] == ["estimator.kind"]
    assert "crazyflie-ekf" in reasons[0]
