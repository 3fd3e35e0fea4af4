"""New scenario fields: moving targets that start later, per-agent circle radii, and an
explicit initial controller state — each checked against its closed form."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from run_helpers import variant

from niswarm.orchestrator import PlantKind, load_scenario, run_scenario, validate_file
from niswarm.orchestrator.scenario import ScenarioSignals, ordered_agents

CIRCLE_T1 = ('trajectory = { kind = "static-then-velocity", position = [0.0, 0.0, 1.0], t_start = 25.0, '
             'velocity = [0.1, 0.0, 0.0] }')
PHASES = "phases = [0.0, 1.5707963267948966, 3.141592653589793, 4.71238898038469]"


def _target(tmp_path: Path, trajectory: str, **extra: str) -> Path:
    return variant(tmp_path, "exp1", replace={CIRCLE_T1: f"trajectory = {trajectory}", **extra})


def test_circle_target_waits_until_t_start(tmp_path: Path) -> None:
    path = _target(tmp_path, '{ kind = "circle", centre = [0.0, 0.0, 1.0], radius = 2.0, '
                             'angular_rate = 0.5, phase = 0.25, t_start = 10.0 }')
    sc = load_scenario(path).scenario
    signals = ScenarioSignals.from_scenario(sc)
    t = np.array([0.0, 5.0, 10.0, 12.0])
    r = signals.targets(t)[:, 0]
    held = [2.0 * math.cos(0.25), 2.0 * math.sin(0.25), 1.0]
    np.testing.assert_allclose(r[:3], [held] * 3, atol=1e-15)
    a = 0.5 * 2.0 + 0.25
    np.testing.assert_allclose(r[3], [2.0 * math.cos(a), 2.0 * math.sin(a), 1.0], atol=1e-15)
    assert signals.breakpoints == (10.0,)


def test_lissajous_target_waits_until_t_start(tmp_path: Path) -> None:
    path = _target(tmp_path, '{ kind = "lissajous", centre = [0.0, 0.0, 1.0], amplitude = [1.0, 0.5, 0.0], '
                             'frequency = [0.2, 0.4, 0.0], phase = [0.0, 1.0, 0.0], t_start = 5.0 }')
    signals = ScenarioSignals.from_scenario(load_scenario(path).scenario)
    r = signals.targets(np.array([0.0, 5.0, 7.5]))[:, 0]
    np.testing.assert_allclose(r[0], [0.0, 0.5 * math.sin(1.0), 1.0], atol=1e-15)
    np.testing.assert_allclose(r[1], r[0], atol=1e-15)
    np.testing.assert_allclose(r[2], [math.sin(0.5), 0.5 * math.sin(1.0 + 1.0), 1.0], atol=1e-15)


def test_moving_target_without_t_start_keeps_absolute_time(tmp_path: Path) -> None:
    path = _target(tmp_path, '{ kind = "circle", centre = [0.0, 0.0, 1.0], radius = 1.0, angular_rate = 0.5 }')
    r = ScenarioSignals.from_scenario(load_scenario(path).scenario).targets(np.array([2.0]))[0, 0]
    np.testing.assert_allclose(r, [math.cos(1.0), math.sin(1.0), 1.0], atol=1e-15)


def test_target_t_start_off_the_grid_is_a_problem(tmp_path: Path) -> None:
    path = _target(tmp_path, '{ kind = "circle", centre = [0.0, 0.0, 1.0], radius = 1.0, '
                             'angular_rate = 0.5, t_start = 10.005 }')
    (problem,) = validate_file(path)
    assert problem.path == "targets[0].trajectory.t_start" and "communication point" in problem.message


def test_circle_formation_takes_a_radius_per_agent(tmp_path: Path) -> None:
    path = variant(tmp_path, "exp1", replace={"radius = 1.0": "radius = [1.0, 1.5, 2.0, 2.5]"})
    sc = load_scenario(path).scenario
    h = ScenarioSignals.from_scenario(sc).formation(np.array([0.0, 3.0]))
    radii = np.linalg.norm(h[..., :2], axis=2)
    np.testing.assert_allclose(radii, [[1.0, 1.5, 2.0, 2.5]] * 2, rtol=1e-14)
    a = 0.02 * 3.0 + math.pi / 2
    np.testing.assert_allclose(h[1, 1], [1.5 * math.cos(a), 1.5 * math.sin(a), 0.0], atol=1e-15)


@pytest.mark.parametrize(("radius", "fragment"), [
    ("[1.0, 1.5]", "needs one radius per agent of group 'A' (or one for the group): 4 (got 2)"),
    ("[1.0, -1.5, 2.0, 2.5]", "'radius' must be > 0 and finite"),
    ('"wide"', "'radius' must be a number or a list of numbers"),
])
def test_bad_radius_is_one_located_problem(tmp_path: Path, radius: str, fragment: str) -> None:
    path = variant(tmp_path, "exp1", replace={"radius = 1.0": f"radius = {radius}"})
    (problem,) = validate_file(path)
    assert problem.path == "groups[0].formation.radius" and fragment in problem.message
    assert problem.line == next(k for k, line in enumerate(path.read_text().splitlines(), 1)
                                if "radius =" in line)


def _explicit(tmp_path: Path, table: str, start: str = 'start = "explicit"') -> Path:
    return variant(tmp_path, "exp1", replace={
        "sigma = 20.0": f"sigma = 20.0\n{start}\ninitial_state = {table}",
        "duration = 40.0": "duration = 0.02"})


def test_explicit_initial_state_reaches_the_first_command(tmp_path: Path) -> None:
    # N(s) = -(s+1)/(s+10) realised as A = -10, B = 1, C = 9, D = -1 (one state per axis):
    # u(0) = sigma (C x_c(0) + D xi(0)) on each axis.
    xc = {"cf1": (0.1, -0.2, 0.3), "cf3": (0.05, 0.0, -0.4)}
    table = "{ " + ", ".join(f"{n} = {{ x = [{x}], y = [{y}], z = [{z}] }}" for n, (x, y, z) in xc.items()) + " }"
    loaded = load_scenario(_explicit(tmp_path, table))
    rec = run_scenario(loaded, plant=PlantKind.DOUBLE_INTEGRATOR).recording
    names = [a.name for a in ordered_agents(loaded.scenario)]
    expected = np.array([20.0 * (9.0 * np.array(xc.get(n, (0.0, 0.0, 0.0))) - rec.xi[0, i])
                         for i, n in enumerate(names)])
    np.testing.assert_allclose(rec.u[0], expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("table", "start", "where", "fragment"), [
    ("{ cf1 = { x = [0.1, 0.2], y = [0.0], z = [0.0] } }", 'start = "explicit"',
     "controller.initial_state.cf1.x", "needs one value per controller state: 1 (got 2)"),
    ("{ cf9 = { x = [0.1], y = [0.0], z = [0.0] } }", 'start = "explicit"',
     "controller.initial_state.cf9", "unknown agent 'cf9'"),
    ("{ cf1 = { x = [0.1], y = [0.0], z = [0.0] } }", 'start = "zero"',
     "controller.initial_state", 'is used only with start = "explicit"'),
    ("{ cf1 = { x = [0.1], y = [0.0] } }", 'start = "explicit"',
     "controller.initial_state.cf1.z", "required field 'z' is missing"),
])
def test_bad_initial_state_is_located(tmp_path: Path, table: str, start: str, where: str, fragment: str) -> None:
    (problem,) = validate_file(_explicit(tmp_path, table, start))
    assert problem.path == where and fragment in problem.message
