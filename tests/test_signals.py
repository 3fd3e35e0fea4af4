"""Target trajectories and formations against their closed forms."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import TypeAdapter

from niswarm.orchestrator import ScenarioSignals, load_scenario
from niswarm.orchestrator.scenario import Formation, Trajectory, formation_signal, target_signal

ROOT = Path(__file__).resolve().parents[1]
T = np.linspace(0.0, 40.0, 4001)
_traj = TypeAdapter(Trajectory)
_form = TypeAdapter(Formation)


def test_exp1_signals_match_the_paper() -> None:
    sig = ScenarioSignals.from_scenario(load_scenario(ROOT / "scenarios/exp1.toml").scenario)
    h, r = sig.formation(T), sig.targets(T)
    assert h.shape == (4001, 4, 3) and r.shape == (4001, 1, 3)
    for i in range(4):
        phase = i * math.pi / 2
        np.testing.assert_allclose(h[:, i, 0], np.cos(0.02 * T + phase), atol=1e-15)
        np.testing.assert_allclose(h[:, i, 1], np.sin(0.02 * T + phase), atol=1e-15)
        np.testing.assert_array_equal(h[:, i, 2], 0.0)
    expected_x = np.where(T < 25.0, 0.0, 0.1 * (T - 25.0))
    np.testing.assert_allclose(r[:, 0, 0], expected_x, atol=1e-15)
    np.testing.assert_array_equal(r[:, 0, 2], 1.0)
    assert sig.breakpoints == (25.0,)


def test_exp2_formation_phases_follow_global_index() -> None:
    sig = ScenarioSignals.from_scenario(load_scenario(ROOT / "scenarios/exp2.toml").scenario)
    h = sig.formation(np.array([3.0]))
    for i in range(6):
        a = 0.02 * 3.0 + 2 * i * math.pi / 3
        np.testing.assert_allclose(h[0, i, :2], [math.cos(a), math.sin(a)], atol=1e-14)


def test_waypoints_are_c2_and_rest_at_ends() -> None:
    tr = _traj.validate_python({"kind": "waypoints", "times": [0.0, 2.0, 5.0],
                                "positions": [[0, 0, 1], [1, 2, 1], [3, 0, 2]]})
    sig = target_signal(tr)
    np.testing.assert_allclose(sig(np.array([0.0, 2.0, 5.0])), [[0, 0, 1], [1, 2, 1], [3, 0, 2]],
                               atol=1e-12)
    eps = 1e-4
    # velocity ~ 0 at both ends (clamped), by central differences inside the interval
    for t_end in (0.0 + eps, 5.0 - eps):
        v = (sig(np.array([t_end + eps])) - sig(np.array([t_end - eps]))) / (2 * eps)
        assert np.abs(v).max() < 1e-3
    # C2 at the interior knot: second differences agree from both sides
    def acc(t: float) -> np.ndarray:
        p = sig(np.array([t - eps, t, t + eps]))
        return (p[0] - 2 * p[1] + p[2]) / eps**2
    np.testing.assert_allclose(acc(2.0 - 10 * eps), acc(2.0 + 10 * eps), atol=2e-2)
    np.testing.assert_allclose(sig(np.array([-1.0, 9.0])), [[0, 0, 1], [3, 0, 2]], atol=1e-12)
    assert sig.breakpoints == (0.0, 5.0)


def test_circle_and_lissajous_targets() -> None:
    circle = target_signal(_traj.validate_python(
        {"kind": "circle", "centre": [1, 2, 3], "radius": 0.5, "angular_rate": 2.0, "phase": 0.1}))
    p = circle(np.array([0.7]))[0]
    np.testing.assert_allclose(p, [1 + 0.5 * math.cos(1.5), 2 + 0.5 * math.sin(1.5), 3], atol=1e-15)
    liss = target_signal(_traj.validate_python(
        {"kind": "lissajous", "centre": [0, 0, 1], "amplitude": [1, 0.5, 0.1],
         "frequency": [1, 2, 3], "phase": [0, 0.5, 0]}))
    np.testing.assert_allclose(liss(np.array([1.0]))[0],
                               [math.sin(1), 0.5 * math.sin(2.5), 1 + 0.1 * math.sin(3)], atol=1e-15)


def test_piecewise_formation_switches_at_segment_starts() -> None:
    f = formation_signal(_form.validate_python({"kind": "piecewise", "segments": [
        {"t_start": 0.0, "offsets": [[1, 0, 0], [-1, 0, 0]]},
        {"t_start": 10.0, "offsets": [[0, 1, 0], [0, -1, 0]]}]}))
    h = f(np.array([0.0, 9.99, 10.0, 30.0]))
    np.testing.assert_array_equal(h[:2, 0], [[1, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(h[2:, 1], [[0, -1, 0], [0, -1, 0]])
    assert f.breakpoints == (10.0,)
