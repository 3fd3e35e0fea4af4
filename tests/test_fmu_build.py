"""The FMU pipeline: validation, reproducibility, archive layout and safety, rebuild, CLI."""

from __future__ import annotations

import hashlib
import shutil
import stat
import warnings
import zipfile
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from niswarm.fmus import (
    ArchiveLimits,
    UnsafeArchiveError,
    build_fmu,
    default_requests,
    extract_fmu,
    inspect_fmu,
    safe_extract,
)
from niswarm.models import ContinuousModel, Variable, controller_model, double_integrator_model
from niswarm.orchestrator.cli import main

PAPER = ([[-10.0]], [1.0], [9.0], -1.0)


@pytest.fixture(scope="module")
def defaults(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The default FMUs (paper controller, double integrator, quadcopter if present)."""
    out = tmp_path_factory.mktemp("defaults")
    return {r.model.name: build_fmu(r.model, out, integration_step=r.integration_step).path
            for r in default_requests()}


def test_every_default_fmu_validates(defaults: dict[str, Path], tmp_path: Path) -> None:
    extra = [build_fmu(controller_model([[-5.0, -6.0], [1.0, 0.0]], [1.0, 0.0], [2.0, 5.0],
                                        0.0, sigma=2.0, name="ctrl_d0"), tmp_path).path]
    for path in [*defaults.values(), *extra]:
        assert validate_fmu(str(path)) == [], path.name


def test_build_is_reproducible(defaults: dict[str, Path], tmp_path: Path) -> None:
    for name, first in defaults.items():
        model = next(r.model for r in default_requests() if r.model.name == name)
        again = build_fmu(model, tmp_path / name)
        assert again.sha256 == hashlib.sha256(first.read_bytes()).hexdigest(), name
        with zipfile.ZipFile(first) as a, zipfile.ZipFile(again.path) as b:
            assert a.read("modelDescription.xml") == b.read("modelDescription.xml")


def test_guid_is_a_hash_of_the_content(defaults: dict[str, Path], tmp_path: Path) -> None:
    paper = read_model_description(str(defaults["sni_controller"])).guid  # sigma = 20
    other = read_model_description(str(build_fmu(controller_model(*PAPER, sigma=1.0),
                                                 tmp_path).path)).guid
    assert paper != other  # a different start value is a different FMU
    assert all(len(g) == 38 and g.startswith("{") for g in (paper, other))


def test_archive_layout(defaults: dict[str, Path]) -> None:
    path = defaults["double_integrator"]
    with zipfile.ZipFile(path) as zf:
        names = zf.namelist()
        assert names == sorted(names)
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert "binaries/linux64/double_integrator.so" in names
    md = read_model_description(str(path))
    listed = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
    assert sorted(listed) == ["double_integrator_casadi.c", "double_integrator_model.c",
                              "niswarm_core.c", "niswarm_fmi2.c"]
    assert all(f"sources/{f}" in names for f in listed)
    assert "sources/fmi2Functions.h" in names


def test_model_structure_and_units(defaults: dict[str, Path]) -> None:
    ctrl = read_model_description(str(defaults["sni_controller"]))
    deps = {u.variable.name: [d.name for d in u.dependencies] for u in ctrl.outputs}
    assert deps == {"u.x": ["xi.x"], "u.y": ["xi.y"], "u.z": ["xi.z"]}
    plant = read_model_description(str(defaults["double_integrator"]))
    assert all(u.dependencies == [] for u in plant.outputs)
    init = {u.variable.name: [d.name for d in u.dependencies] for u in plant.initialUnknowns}
    assert init["pos.y"] == ["init_pos.y"] and init["q.w"] == []
    units = {u.name: u.baseUnit for u in plant.unitDefinitions}
    assert (units["m/s2"].m, units["m/s2"].s) == (1, -2)
    assert plant.coSimulation.canGetAndSetFMUstate




def test_inconsistent_models_are_rejected(tmp_path: Path) -> None:
    good = double_integrator_model()
    bad_name = ContinuousModel(**{**{f: getattr(good, f) for f in good.__slots__},
                                  "name": "not an identifier"})
    with pytest.raises(ValueError, match="C identifier"):
        build_fmu(bad_name, tmp_path)
    short = ContinuousModel(**{**{f: getattr(good, f) for f in good.__slots__},
                               "inputs": good.inputs[:3]})
    with pytest.raises(ValueError, match="input 1 must have 3 elements"):
        build_fmu(short, tmp_path)
    with pytest.raises(ValueError, match="'integration_step' must be > 0"):
        build_fmu(good, tmp_path, integration_step=0.0)


def test_project_function_is_applied(tmp_path: Path) -> None:
    """A unit-circle oscillator with renormalisation after every sub-step keeps |x| = 1."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    var = Variable
    model = ContinuousModel(
        name="circle", description="x' = w J x, projected on |x| = 1",
        states=(var("c.x", "1", 1.0), var("c.y", "1", 0.0)),
        inputs=(var("w", "rad/s", 3.0),), outputs=(var("c.x", "1", 1.0), var("c.y", "1", 0.0)),
        parameters=(var("phase", "rad", 0.0),),
        ode=ca.Function("ode", [x, u, p], [ca.vertcat(-u * x[1], u * x[0])]),
        output=ca.Function("output", [x, u, p], [x]),
        init=ca.Function("init", [p], [ca.vertcat(ca.cos(p), ca.sin(p))]),
        project=ca.Function("project", [x], [x / ca.norm_2(x)]))
    path = build_fmu(model, tmp_path, integration_step=0.05).path
    assert validate_fmu(str(path)) == []
    res = simulate_fmu(str(path), stop_time=10.0, step_size=0.5, output=["c.x", "c.y"],
                       start_values={"phase": 0.25})
    radius = np.hypot(res["c.x"], res["c.y"])
    assert np.max(np.abs(radius - 1.0)) < 1e-14  # projected: exact up to round-off
    # With |x| projected back to 1, every RK4 sub-step of 0.05 s turns x by exactly
    # arg R(i w h), R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (RK4's stability function).
    z = 3.0j * 0.05
    turn = np.angle(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)
    angle = np.unwrap(np.arctan2(res["c.y"], res["c.x"]))
    substeps = np.round(res["time"] / 0.05)
    assert np.max(np.abs(angle - (0.25 + substeps * turn))) < 1e-12
    # integration_step 0.07 s in 0.5 s communication steps: 7 sub-steps of 0.07 s and a
    # last one shortened to 0.01 s, so each communication step turns by exactly this:
    res = simulate_fmu(str(path), stop_time=10.0, step_size=0.5, output_interval=0.5,
                       output=["c.x", "c.y"], start_values={"integration_step": 0.07})

    def rk4_turn(dt: float) -> float:
        z = 3.0j * dt
        return float(np.angle(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24))

    per_step = 7 * rk4_turn(0.07) + rk4_turn(0.5 - 7 * 0.07)
    angle = np.unwrap(np.arctan2(res["c.y"], res["c.x"]))
    k = np.round(res["time"] / 0.5)
    assert np.max(np.abs(angle - k * per_step)) < 1e-12


def _zip(path: Path, entries: list[tuple[zipfile.ZipInfo | str, bytes]]) -> Path:
    with warnings.catch_warnings(), zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        warnings.simplefilter("ignore")  # zipfile warns about the duplicate-name case
        for info, data in entries:
            zf.writestr(info, data)
    return path


def test_unsafe_archives_are_refused(tmp_path: Path) -> None:
    link = zipfile.ZipInfo("binaries/link")
    link.create_system = 3
    link.external_attr = (stat.S_IFLNK | 0o777) << 16
    cases = {"dotdot": [("../evil.txt", b"x")], "absolute": [("/tmp/evil.txt", b"x")],
             "backslash": [("a\\b.txt", b"x")], "symlink": [(link, b"/etc/passwd")],
             "bomb": [("big.bin", bytes(50 << 20))],
             "duplicate": [("a.txt", b"1"), ("a.txt", b"2")]}
    for label, entries in cases.items():
        archive = _zip(tmp_path / f"{label}.zip", entries)
        dest = tmp_path / f"out_{label}"
        dest.mkdir()
        with pytest.raises(UnsafeArchiveError):
            safe_extract(archive, dest)
        assert list(dest.iterdir()) == [], label  # refused before writing anything
    many = _zip(tmp_path / "many.zip", [(f"f{i}", b"") for i in range(20)])
    with pytest.raises(UnsafeArchiveError, match="entries"):
        safe_extract(many, tmp_path, limits=ArchiveLimits(max_entries=10))


def test_extract_fmu_reuses_a_complete_extraction(defaults: dict[str, Path], tmp_path: Path) -> None:
    dest = extract_fmu(defaults["sni_controller"], tmp_path / "ctrl")
    assert (dest / "modelDescription.xml").is_file()
    (dest / "marker").write_text("kept")
    assert extract_fmu(defaults["sni_controller"], tmp_path / "ctrl") == dest
    assert (dest / "marker").read_text() == "kept"


def test_fmpy_compile_rebuilds_working_binaries(defaults: dict[str, Path], tmp_path: Path) -> None:
    """fmpy's CMake route (`fmpy compile`) rebuilds the binaries from sources/ alone.

    CMake builds export every symbol; both libraries are loaded RTLD_GLOBAL to show that
    the per-model table stays private (a shared `nsw_model` would mix the two models).
    """
    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    import ctypes

    from fmpy.build import build_platform_binary

    dirs = {}
    for name in ("double_integrator", "sni_controller"):
        unzip = extract_fmu(defaults[name], tmp_path / name)
        shutil.rmtree(unzip / "binaries")
        build_platform_binary(str(unzip.resolve()))
        lib = unzip / "binaries" / "linux64" / f"{name}.so"
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
        dirs[name] = unzip
    sig = np.array([(0.0, 1.0, 0.0, 0.0)], dtype=[("time", float), ("xi.x", float),
                                                    ("xi.y", float), ("xi.z", float)])
    res = simulate_fmu(str(dirs["sni_controller"]), stop_time=1.0, step_size=0.01, input=sig,
                       output=["u.x"], start_values={"sigma": 1.0})
    exact = -0.1 - 0.9 * np.exp(-10.0 * res["time"])
    assert np.max(np.abs(res["u.x"] - exact)) < 1e-6
    res = simulate_fmu(str(dirs["double_integrator"]), stop_time=1.0, step_size=0.01,
                       output=["pos.z"], start_values={"init_vel.z": 2.0})
    assert np.max(np.abs(res["pos.z"] - 2.0 * res["time"])) < 1e-12


def _cli(argv: list[str]) -> int:
    return main(argv)


def test_cli_build_and_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _cli(["fmus", "build", "--out", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(default_requests())
    for line in lines:
        path, sha = line.split("  sha256=")
        assert hashlib.sha256(Path(path).read_bytes()).hexdigest() == sha
    assert _cli(["fmus", "info", str(tmp_path / "sni_controller.fmu")]) == 0
    text = capsys.readouterr().out
    assert "u.x <- xi.x" in text and "sigma [1] = 20" in text
    info = inspect_fmu(tmp_path / "double_integrator.fmu")
    assert [p.name for p in info.inputs] == ["a_cmd.x", "a_cmd.y", "a_cmd.z", "yaw_cmd",
                                            "wind.x", "wind.y", "wind.z", "motors_off"]
    assert info.platforms == ("linux64",)
    assert _cli(["fmus", "info", str(tmp_path / "missing.fmu")]) == 1


def test_cli_build_from_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = Path(__file__).parents[1] / "scenarios" / "exp1.toml"  # shipped: must exist
    assert _cli(["fmus", "build", str(scenario), "--out", str(tmp_path)]) == 0
    built = {Path(line.split()[0]).name for line in capsys.readouterr().out.splitlines()}
    assert "sni_controller.fmu" in built


def test_unusual_names_survive_into_c_and_xml(tmp_path: Path) -> None:
    """Quotes, backslashes and non-ASCII in a name: flat naming, exact text in messages."""
    import dataclasses

    from fmu_helpers import Instance, Unit

    good = double_integrator_model()
    odd = 'a_cmd "x" \\ é?1'
    model = dataclasses.replace(good, inputs=(Variable(odd, "m/s2", 0.0, "odd"),) + good.inputs[1:])
    path = build_fmu(model, tmp_path).path
    assert validate_fmu(str(path)) == []
    unit = Unit(path, tmp_path / "u")
    assert unit.md.variableNamingConvention == "flat" and odd in unit.vr
    inst = Instance(unit, "odd")
    inst.start()
    with pytest.raises(Exception, match="failed with status 3"):
        inst.set({odd: float("nan")})
    assert any(f"'{odd}' must be finite" in m for _, m in inst.messages)
    inst.free()


def test_scenario_requests_follow_the_scenario(tmp_path: Path) -> None:
    """exp1 with the double integrator: the paper controller (sigma 20) and that plant."""
    from niswarm.orchestrator import load_scenario, scenario_requests

    source = Path(__file__).parents[1] / "scenarios" / "exp1.toml"  # shipped: must exist
    text = source.read_text()
    assert 'model = "quadcopter"' in text
    path = tmp_path / "di.toml"
    path.write_text(text.replace('model = "quadcopter"', 'model = "double-integrator"')
                    .replace("integration_step = 0.001", "integration_step = 0.002"))
    requests = scenario_requests(load_scenario(path).scenario)
    assert [r.model.name for r in requests] == ["sni_controller", "double_integrator"]
    assert {r.integration_step for r in requests} == {0.002}
    start = {v.name: v.start for v in requests[0].model.parameters}
    # realise(-(s + 1)/(s + 10)): A = -10, B = 1, C = 9, D = -1
    assert (start["sigma"], start["A[1,1]"], start["B[1]"], start["C[1]"], start["D"]) == \
        (20.0, -10.0, 1.0, 9.0, -1.0)


def test_an_identical_fmu_is_reused_and_a_changed_one_rebuilt(tmp_path: Path) -> None:
    from niswarm.models import double_integrator_model

    first = build_fmu(double_integrator_model(), tmp_path)
    mtime = first.path.stat().st_mtime_ns
    again = build_fmu(double_integrator_model(), tmp_path)
    assert again.sha256 == first.sha256 and first.path.stat().st_mtime_ns == mtime  # not rewritten
    forced = build_fmu(double_integrator_model(), tmp_path, rebuild=True)
    assert forced.sha256 == first.sha256  # reproducible: the rebuild is byte-identical
    changed = build_fmu(double_integrator_model(), tmp_path, integration_step=2e-3)
    assert changed.sha256 != first.sha256  # another description: compiled anew
    first.path.write_bytes(b"corrupt")
    repaired = build_fmu(double_integrator_model(), tmp_path)
    assert repaired.sha256 == first.sha256
