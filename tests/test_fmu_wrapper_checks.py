"""The generic C wrapper: fmi2DoStep checks the communication point against the instance's
time; the generated sources compile without warnings (gcc and fmpy's CMake route)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmu_helpers import Instance, Unit

from niswarm.fmus import build_fmu, default_requests, extract_fmu
from niswarm.models import controller_model, double_integrator_model, imu_kalman_model

WARNINGS = ["-Wall", "-Wextra", "-Wpedantic", "-Werror"]
RTOL = 1e-9  # NSW_TIME_RTOL in fmus/c/niswarm_core.c, documented in docs/fmus.md


@pytest.fixture(scope="module")
def di(tmp_path_factory: pytest.TempPathFactory) -> Unit:
    out = tmp_path_factory.mktemp("di")
    return Unit(build_fmu(double_integrator_model(), out).path, out / "u")


@pytest.fixture(scope="module")
def ctrl(tmp_path_factory: pytest.TempPathFactory) -> Unit:
    out = tmp_path_factory.mktemp("ctrl")
    model = controller_model([[-10.0]], [1.0], [9.0], -1.0, sigma=2.0)
    return Unit(build_fmu(model, out).path, out / "u")


@pytest.fixture(scope="module")
def defaults(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    out = tmp_path_factory.mktemp("defaults")
    return [build_fmu(r.model, out, integration_step=r.integration_step).path
            for r in default_requests()] + [build_fmu(imu_kalman_model(), out).path]


def _errors(inst: Instance) -> str:
    return " | ".join(m for s, m in inst.messages if s == 3)


@pytest.mark.parametrize(("target", "kind"), [(7.0, "jump forward"), (0.0, "step back"),
                                              (0.4, "step back")])
def test_a_communication_point_off_the_instance_time_is_an_error(di: Unit, target: float,
                                                                 kind: str) -> None:
    inst = Instance(di, "off")
    inst.start()
    inst.set({"a_cmd.x": 1.0})
    for k in range(5):
        inst.slave.doStep(0.1 * k, 0.1)  # now at t = 0.5 (to round-off)
    before = inst.get(["pos.x"])
    with pytest.raises(FMICallException):
        inst.slave.doStep(target, 0.1)
    text = _errors(inst)
    assert f"currentCommunicationPoint = {target:.17g} s but the instance is at t = 0.5" in text
    assert kind in text
    assert inst.get(["pos.x"]) == before  # nothing was integrated
    with pytest.raises(FMICallException):  # the instance is in the error state ...
        inst.slave.doStep(0.5, 0.1)
    inst.slave.reset()  # ... until reset, as FMI 2.0 prescribes
    inst.start()
    inst.slave.doStep(0.0, 0.1)
    inst.free()


def test_the_tolerance_is_relative_with_a_1_ns_floor(ctrl: Unit) -> None:
    inst = Instance(ctrl, "tol")
    inst.start(t0=1000.0)
    inst.slave.doStep(1000.0 + 0.9 * RTOL * 1000.0, 0.5)  # inside 1e-9 * |t|: accepted
    t = 1000.0 + 0.9 * RTOL * 1000.0 + 0.5  # the instance adopts the master's point
    with pytest.raises(FMICallException):
        inst.slave.doStep(t + 1.1 * RTOL * t, 0.5)
    assert "jump forward" in _errors(inst)
    inst.free()
    inst = Instance(ctrl, "floor")
    inst.start(t0=0.0)
    inst.slave.doStep(0.9e-9, 0.25)  # |t| < 1 s: the tolerance is 1 ns
    with pytest.raises(FMICallException):
        inst.slave.doStep(0.25 - 2e-9, 0.25)
    assert "step back" in _errors(inst)
    inst.free()


@pytest.mark.parametrize("master", ["t0 + k h", "t += h", "integer ns"])
def test_long_runs_of_every_usual_master_clock_are_accepted(ctrl: Unit, master: str) -> None:
    """20,000 steps of h = 1 ms from t0 = 3.7 s: niswarm's clock, an accumulating one (fmpy's
    loop), and libcosim's integer nanoseconds; none trips the check."""
    inst = Instance(ctrl, master.replace(" ", ""))
    t0, h, n = 3.7, 1e-3, 20_000
    inst.start(t0=t0)
    inst.set({"xi.x": 1.0})
    t = t0
    for k in range(n):
        if master == "t0 + k h":
            t = t0 + k * h
        elif master == "integer ns":
            t = (3_700_000_000 + k * 1_000_000) * 1e-9
        inst.slave.doStep(t, h)  # raises FMICallException on any refusal
        if master == "t += h":
            t += h
    assert _errors(inst) == ""
    assert inst.slave.getRealStatus(2) == pytest.approx(t0 + n * h, abs=1e-9)  # last time
    inst.free()


# ------------------------------------------------------------------- warnings

def _sources(fmu: Path, workdir: Path) -> tuple[Path, list[str]]:
    unzip = extract_fmu(fmu, workdir / fmu.stem)
    md = read_model_description(str(unzip))
    return unzip / "sources", list(md.buildConfigurations[0].sourceFileSets[0].sourceFiles)


def _gcc(src: Path, files: list[str], out: Path) -> subprocess.CompletedProcess[str]:
    cmd = ["gcc", "-c", "-O2", "-fPIC", *WARNINGS, "-I", str(src)]
    out.mkdir(parents=True, exist_ok=True)
    return subprocess.run([*cmd, *[str(src / f) for f in files], ], cwd=out,
                          capture_output=True, text=True, check=False)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc is not installed")
def test_shipped_sources_compile_with_all_warnings_as_errors(defaults: list[Path],
                                                             tmp_path: Path) -> None:
    for fmu in defaults:
        src, files = _sources(fmu, tmp_path)
        assert "niswarm_fmi2.c" in files
        proc = _gcc(src, files, tmp_path / "obj" / fmu.stem)
        assert proc.returncode == 0, f"{fmu.name}:\n{proc.stderr}"
        assert proc.stderr == "", proc.stderr
    # the flags do bite: an unused parameter, as CasADi writes them, fails the same command
    (src / "control.c").write_text("int control(int *iw) { return 0; }\n")
    proc = _gcc(src, ["control.c"], tmp_path / "obj" / "control")
    assert proc.returncode != 0 and "unused parameter" in proc.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_fmpy_compile_with_warning_as_error(defaults: list[Path], tmp_path: Path) -> None:
    """`fmpy compile --all-warnings --warning-as-error` (-Wall -Wextra -Wpedantic, CMake's
    COMPILE_WARNING_AS_ERROR) rebuilds each shipped FMU from its sources."""
    for fmu in defaults:
        copy = tmp_path / fmu.name
        shutil.copy(fmu, copy)
        proc = subprocess.run([sys.executable, "-m", "fmpy", "compile", "--all-warnings",
                               "--warning-as-error", str(copy)], capture_output=True, text=True,
                              check=False, cwd=tmp_path)
        assert proc.returncode == 0, f"{fmu.name}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
        assert "warning" not in proc.stdout.lower(), proc.stdout[-3000:]
