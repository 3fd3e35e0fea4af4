"""Scenario validation: every broken file gets its own message, location and no traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from niswarm.orchestrator import ScenarioError, load_scenario, validate_file
from niswarm.orchestrator.cli import main

ROOT = Path(__file__).resolve().parents[1]
EXP1 = ROOT / "scenarios" / "exp1.toml"
EXP2 = ROOT / "scenarios" / "exp2.toml"


def _write(tmp_path: Path, base: Path, old: str, new: str) -> Path:
    text = base.read_text()
    assert old in text, f"test setup: {old!r} not in {base.name}"
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new, 1))
    return path


def _line_of(path: Path, needle: str) -> int:
    """Line of the first (or, for ``text#n``, the n-th) line containing the needle."""
    text, _, nth = needle.partition("#")
    hits = [k for k, line in enumerate(path.read_text().splitlines(), start=1) if text in line]
    return hits[int(nth or 1) - 1]


@pytest.mark.parametrize("base", [EXP1, EXP2], ids=["exp1", "exp2"])
def test_shipped_scenarios_are_valid(base: Path) -> None:
    assert validate_file(base) == []
    loaded = load_scenario(base)
    assert loaded.scenario.simulation.duration == 40.0


# (base, old text, new text, expected path, expected message fragment, line needle)
BROKEN = [
    ("unknown-agent", EXP2, '{ between = ["cf5", "cf6"] }', '{ between = ["cf5", "cf9"] }',
     "graph.edges[4].between", "unknown agent 'cf9'", '"cf9"'),
    ("agent-in-two-groups", EXP2, 'agents = ["cf4", "cf5", "cf6"]', 'agents = ["cf4", "cf5", "cf3"]',
     "groups[1].agents[2]", "agent 'cf3' is already in group 'A'", '"cf5", "cf3"]'),
    ("cycle-between-groups", EXP2, '{ source = "cf2", sink = "cf6", weight = -1.0 },',
     '{ source = "cf2", sink = "cf6", weight = -1.0 },\n    { source = "cf4", sink = "cf3", weight = 1.0 },\n'
     '    { source = "cf5", sink = "cf3", weight = -1.0 },',
     "graph.links", "cycle", "links = ["),
    ("row-sum-nonzero", EXP2, '{ source = "cf2", sink = "cf6", weight = -1.0 },',
     '{ source = "cf2", sink = "cf6", weight = 1.0 },',
     "graph.links", "cf6", "links = ["),
    ("group-without-pin", EXP2, '    { target = "T3", agent = "cf4" },\n    { target = "T3", agent = "cf5" },\n', "",
     "groups[1]", "no agent is pinned", "[[groups]]#2"),
    ("not-sni", EXP1, "num = [-1.0, -1.0]", "num = [1.0, 1.0]",
     "controller.transfer_function", "N(0)", "[controller.transfer_function]"),
    ("sigma-not-positive", EXP1, "sigma = 20.0", "sigma = -1.0",
     "controller.sigma", "'sigma' must be > 0 (got -1.0)", "sigma = -1.0"),
    ("step-not-positive", EXP1, "communication_step = 0.01", "communication_step = 0.0",
     "simulation.communication_step", "'communication_step' must be > 0 (got 0.0)", "communication_step = 0.0"),
    ("duration-not-whole", EXP1, "duration = 40.0", "duration = 40.005",
     "simulation.duration", "whole number of communication steps", "duration = 40.005"),
    ("wrong-type", EXP1, 'position = [0.6, -0.3, 0.5]', 'position = [0.6, "high", 0.5]',
     "agents[0].position[1]", "must be of type float (got 'high')", '"high"'),
    ("unknown-field", EXP1, "seed = 0", "seed = 0\ncolour = 'red'",
     "colour", "unknown field 'colour'", "colour ="),
    ("event-off-grid", EXP1, "t_start = 25.0", "t_start = 25.005",
     "targets[0].trajectory.t_start", "communication point", "t_start = 25.005"),
    ("unknown-plant-parameter", EXP1, 'model = "quadcopter"', 'model = "quadcopter"\nparameters = { mas = 0.03 }',
     "plant.parameters", "quadcopter has no parameter 'mas'", "parameters = { mas"),
    ("record-every-not-dividing", EXP1, "plots = false", "plots = false\nrecord_every = 7",
     "outputs.record_every", "must divide the 4000 communication steps (got 7)", "record_every = 7"),
    ("unknown-kind", EXP1, 'kind = "static-then-velocity"', 'kind = "teleport"',
     "targets[0].trajectory", "unknown kind 'teleport'", '"teleport"'),
]


@pytest.mark.parametrize("case", BROKEN, ids=[c[0] for c in BROKEN])
def test_broken_scenario_reports_message_and_location(tmp_path: Path, case: tuple) -> None:
    _, base, old, new, want_path, want_fragment, line_needle = case
    path = _write(tmp_path, base, old, new)
    problems = validate_file(path)
    matching = [p for p in problems if p.path == want_path and want_fragment in p.message]
    assert matching, f"no problem at {want_path!r} containing {want_fragment!r}: {problems}"
    assert matching[0].file == str(path)
    assert matching[0].line == _line_of(path, line_needle)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert isinstance(info.value, ValueError)
    assert len(info.value.problems) == len(problems)


def test_toml_syntax_error_has_line(tmp_path: Path) -> None:
    path = _write(tmp_path, EXP1, "duration = 40.0", "duration = = 40.0")
    problems = validate_file(path)
    assert len(problems) == 1
    assert "TOML syntax error" in problems[0].message
    assert problems[0].line == _line_of(path, "duration = = 40.0")


def test_all_problems_reported_at_once(tmp_path: Path) -> None:
    text = EXP1.read_text().replace("sigma = 20.0", "sigma = 0.0").replace(
        "communication_step = 0.01", "communication_step = -0.01").replace(
        'position = [0.6, -0.3, 0.5]', 'position = [0.6, -0.3]')
    path = tmp_path / "many.toml"
    path.write_text(text)
    paths = {p.path for p in validate_file(path)}
    assert {"controller.sigma", "simulation.communication_step", "agents[0].position[2]"} <= paths


def test_schema_and_cross_field_problems_reported_together(tmp_path: Path) -> None:
    # a type error in [controller] must not hide a broken graph reference elsewhere
    text = EXP1.read_text().replace("sigma = 20.0", 'sigma = "abc"').replace(
        '{ between = ["cf3", "cf4"], weight = 1.0 }', '{ between = ["cf3", "cf9"], weight = 1.0 }')
    path = tmp_path / "mixed.toml"
    path.write_text(text)
    found = {(p.path, p.message) for p in validate_file(path)}
    assert ("controller.sigma", "'sigma' must be of type float (got 'abc')") in found
    assert ("graph.edges[2].between", "unknown agent 'cf9'") in found


def test_missing_file(tmp_path: Path) -> None:
    problems = validate_file(tmp_path / "nope.toml")
    assert [p.message for p in problems] == ["no such file"]


def test_cli_exit_code_counts_problems_and_never_tracebacks(tmp_path: Path) -> None:
    text = EXP1.read_text().replace("sigma = 20.0", "sigma = 0.0").replace(
        "communication_step = 0.01", "communication_step = -0.01")
    path = tmp_path / "two.toml"
    path.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "niswarm.orchestrator.cli", "validate", str(path)],
                          capture_output=True, text=True, check=False)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stdout + proc.stderr
    assert f"{path}:" in proc.stdout
    assert main(["validate", str(EXP1)]) == 0


def test_cli_json_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = _write(tmp_path, EXP1, "sigma = 20.0", "sigma = -1.0")
    code = main(["validate", "--json", str(path)])
    data = json.loads(capsys.readouterr().out)
    assert code == len(data) == 1
    assert data[0]["path"] == "controller.sigma"


def test_schema_is_generated_from_the_model(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["title"] == "Scenario"
    assert {"simulation", "controller", "agents", "groups", "targets", "graph"} <= set(schema["required"])
