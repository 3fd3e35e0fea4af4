"""Every built-in FMU as FMI 3.0 Co-Simulation, against its FMI 2.0 twin.

The FMI 3.0 FMU of a model compiles the same C core and model code as the FMI 2.0 one with
another entry-point wrapper, so the two must agree bit for bit.  Checked for the quadcopter,
the double integrator, the paper's SNI controller, the imu_kalman estimator and a base
station (time-varying targets):

* fmpy validate reports 0 problems on the FMI 3.0 FMU, whose layout is FMI 3.0's
  (``binaries/x86_64-linux/``, ``sources/buildDescription.xml``) and whose variables are the
  twin's, same names and value references, plus the independent variable ``time``;
* fmpy ``simulate_fmu`` of each FMU alone, with the same input signal and steps, gives the
  FMI 2.0 result exactly (and the outputs move, so equality is not of constants);
* fmi3Get/SetFMUState and the serialisation round trip: run, save, run, restore, rerun
  bit-identical; the serialised bytes equal the FMI 2.0 twin's at the same point;
* fmi3DoStep refuses a skipped step like fmi2DoStep;
* the build cache keeps FMI 2.0 and FMI 3.0 entries apart;
* ``fmpy compile`` rebuilds the binary from ``sources/`` (buildDescription.xml) and the
  rebuilt FMU gives the same numbers; ``niswarm fmus info`` reads the FMI 3.0 FMU.
"""

from __future__ import annotations

import shutil
import zipfile
from collections.abc import Callable
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from niswarm.fmus import build_fmu, controller_request, extract_fmu, format_fmu_info, inspect_fmu, plant_request
from niswarm.models import PlantKind, imu_kalman_model
from niswarm.orchestrator import load_scenario
from niswarm.orchestrator.export import base_station_of

ROOT = Path(__file__).resolve().parents[1]
H = 0.01
STOP = 1.0


def _models() -> dict[str, Callable[[], object]]:
    return {
        "quadcopter": lambda: plant_request(PlantKind.QUADCOPTER).model,
        "double_integrator": lambda: plant_request(PlantKind.DOUBLE_INTEGRATOR).model,
        "controller": lambda: controller_request(num=(-1.0, -1.0), den=(1.0, 10.0), sigma=20.0).model,
        "imu_kalman": imu_kalman_model,
        "base_station": lambda: base_station_of(load_scenario(ROOT / "scenarios" / "exp2.toml").scenario),
    }


KINDS = tuple(_models())


@pytest.fixture(scope="module")
def twins(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """kind -> (FMI 2.0 FMU, FMI 3.0 FMU) of the same model."""
    out = tmp_path_factory.mktemp("fmi3")
    pairs = {}
    for kind, make in _models().items():
        model = make()
        pairs[kind] = (build_fmu(model, out / kind / "fmi2").path,
                       build_fmu(model, out / kind / "fmi3", fmi=3).path)
    return pairs


def _input_signal(fmu: Path) -> np.ndarray | None:
    """A smooth, different signal on every input (None for a model without inputs)."""
    md = fmpy.read_model_description(str(fmu))
    names = [v.name for v in md.modelVariables if v.causality == "input"]
    if not names:
        return None
    t = np.linspace(0.0, STOP, 11)
    cols = [("time", np.float64)] + [(n, np.float64) for n in names]
    signal = np.zeros(len(t), dtype=cols)
    signal["time"] = t
    for k, n in enumerate(names):
        signal[n] = 0.3 * np.sin(2.0 * t + 0.7 * k) + 0.05 * k
    if "motors_off" in names:
        signal["motors_off"] = 0.0  # a switch: keep the motors on
    if "fix_valid" in names:
        signal["fix_valid"] = 1.0
    return signal


def test_fmpy_validates_every_fmi3_fmu(twins: dict[str, tuple[Path, Path]]) -> None:
    for kind, (_, fmu3) in twins.items():
        assert validate_fmu(str(fmu3)) == [], kind


def test_fmi3_layout_and_variables_match_the_twin(twins: dict[str, tuple[Path, Path]]) -> None:
    for kind, (fmu2, fmu3) in twins.items():
        md2, md3 = (fmpy.read_model_description(str(p)) for p in (fmu2, fmu3))
        assert (md2.fmiVersion, md3.fmiVersion) == ("2.0", "3.0"), kind
        ident = md3.coSimulation.modelIdentifier
        names = set(zipfile.ZipFile(fmu3).namelist())
        assert f"binaries/x86_64-linux/{ident}.so" in names, kind
        assert not any(n.startswith("binaries/linux64/") for n in names), kind
        assert {"sources/buildDescription.xml", "sources/niswarm_core.c", "sources/niswarm_fmi3.c",
                "sources/fmi3Functions.h"} <= names, kind
        assert "sources/niswarm_fmi2.c" not in names, kind
        vars2 = [(v.name, v.valueReference, v.causality, v.variability, v.start, v.unit)
                 for v in md2.modelVariables]
        vars3 = [(v.name, v.valueReference, v.causality, v.variability, v.start, v.unit)
                 for v in md3.modelVariables]
        assert vars3[:-1] == vars2, kind
        assert vars3[-1][:3] == ("time", len(vars2), "independent"), kind
        assert {v.type for v in md3.modelVariables} == {"Float64"}, kind
        deps2 = [(u.variable.name, sorted(d.name for d in u.dependencies)) for u in md2.outputs]
        deps3 = [(u.variable.name, sorted(d.name for d in u.dependencies)) for u in md3.outputs]
        assert deps3 == deps2, kind
        init2 = [(u.variable.name, sorted(d.name for d in u.dependencies)) for u in md2.initialUnknowns]
        init3 = [(u.variable.name, sorted(d.name for d in u.dependencies)) for u in md3.initialUnknowns]
        assert init3 == init2, kind


@pytest.mark.parametrize("kind", KINDS)
def test_fmpy_simulates_fmi3_equal_to_fmi2_bit_for_bit(twins: dict[str, tuple[Path, Path]], kind: str) -> None:
    fmu2, fmu3 = twins[kind]
    signal = _input_signal(fmu2)
    runs = [fmpy.simulate_fmu(str(p), stop_time=STOP, output_interval=H, input=signal) for p in (fmu2, fmu3)]
    r2, r3 = runs
    assert r2.dtype.names == r3.dtype.names and len(r2) == len(r3) == round(STOP / H) + 1
    outputs = [n for n in r2.dtype.names if n != "time"]
    assert outputs
    for name in r2.dtype.names:
        assert np.array_equal(r2[name], r3[name]), (kind, name)
    # the run is not trivial: some output changes over it
    assert any(np.ptp(r2[n]) > 1e-6 for n in outputs), kind


def _slave3(fmu: Path, workdir: Path, messages: list[str]) -> FMU3Slave:
    md = fmpy.read_model_description(str(fmu))
    unzip = extract_fmu(fmu, workdir)
    slave = FMU3Slave(guid=md.guid, unzipDirectory=str(unzip),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s3")

    def log(_env: object, _status: int, _cat: bytes, msg: bytes) -> None:
        messages.append(msg.decode())

    slave.instantiate(logMessage=log)
    slave.enterInitializationMode(startTime=0.0)
    slave.exitInitializationMode()
    return slave


def _slave2(fmu: Path, workdir: Path) -> FMU2Slave:
    md = fmpy.read_model_description(str(fmu))
    unzip = extract_fmu(fmu, workdir)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unzip),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="s2")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    return slave


def _vrs(fmu: Path) -> tuple[list[int], list[int]]:
    md = fmpy.read_model_description(str(fmu))
    return ([v.valueReference for v in md.modelVariables if v.causality == "input"],
            [v.valueReference for v in md.modelVariables if v.causality == "output"])


@pytest.mark.parametrize("kind", KINDS)
def test_fmu_state_and_serialisation_round_trip(twins: dict[str, tuple[Path, Path]], kind: str,
                                               tmp_path: Path) -> None:
    fmu2, fmu3 = twins[kind]
    inputs, outputs = _vrs(fmu3)
    messages: list[str] = []
    s3, s2 = _slave3(fmu3, tmp_path / "3", messages), _slave2(fmu2, tmp_path / "2")
    u = [0.1 * (k + 1) for k in range(len(inputs))]

    def run(steps: int, k0: int) -> list[list[float]]:
        rows = []
        for k in range(k0, k0 + steps):
            s3.setFloat64(inputs, u)
            s3.doStep(k * H, H)
            rows.append(s3.getFloat64(outputs))
        return rows

    run(20, 0)
    for k in range(20):  # the FMI 2.0 twin to the same point
        s2.setReal(inputs, u)
        s2.doStep(k * H, H)
    state = s3.getFMUState()
    blob = s3.serializeFMUState(state)
    assert bytes(blob) == bytes(s2.serializeFMUstate(s2.getFMUstate())), kind
    first = run(15, 20)
    s3.setFMUState(state)
    assert run(15, 20) == first, kind
    restored = s3.deserializeFMUState(blob)
    s3.setFMUState(restored)
    assert run(15, 20) == first, kind
    s3.freeFMUState(state)
    s3.freeFMUState(restored)
    assert s3.getFloat64([len(fmpy.read_model_description(str(fmu3)).modelVariables) - 1]) == [35 * H]
    s3.terminate()
    s3.freeInstance()
    s2.terminate()
    s2.freeInstance()
    assert messages == []


def test_fmi3_do_step_refuses_a_skipped_step(twins: dict[str, tuple[Path, Path]], tmp_path: Path) -> None:
    messages: list[str] = []
    s3 = _slave3(twins["double_integrator"][1], tmp_path, messages)
    s3.doStep(0.0, H)
    with pytest.raises(Exception, match="fmi3DoStep"):
        s3.doStep(5 * H, H)
    assert any("fmi3DoStep" in m and "jump forward" in m for m in messages), messages


def test_build_cache_keeps_fmi2_and_fmi3_apart(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("NISWARM_CACHE_DIR", str(tmp_path / "cache"))
    model = plant_request(PlantKind.DOUBLE_INTEGRATOR).model
    b2 = build_fmu(model, tmp_path / "a2")
    b3 = build_fmu(model, tmp_path / "a3", fmi=3)
    entries = sorted(p.parent.name for p in (tmp_path / "cache" / "fmus").glob("*/*.fmu"))
    assert len(entries) == 2 and entries[0] != entries[1]
    again3 = build_fmu(model, tmp_path / "b3", fmi=3)  # from the cache
    again2 = build_fmu(model, tmp_path / "b2", fmi=2)
    assert (again3.sha256, again3.fmi, again2.sha256, again2.fmi) == (b3.sha256, 3, b2.sha256, 2)
    assert b2.sha256 != b3.sha256
    assert fmpy.read_model_description(str(again3.path)).fmiVersion == "3.0"


def test_build_refuses_an_unknown_fmi_version(tmp_path: Path) -> None:
    model = plant_request(PlantKind.DOUBLE_INTEGRATOR).model
    for bad in (1, 4, "3", True):
        with pytest.raises(ValueError, match="'fmi' must be one of 2, 3"):
            build_fmu(model, tmp_path, fmi=bad)


@pytest.mark.skipif(shutil.which("cmake") is None, reason="fmpy compile needs cmake")
def test_fmpy_rebuilds_the_fmi3_binary_from_its_sources(twins: dict[str, tuple[Path, Path]],
                                                       tmp_path: Path) -> None:
    from fmpy.build import build_platform_binary
    from fmpy.util import create_zip_archive

    fmu2, fmu3 = twins["quadcopter"]
    unzip = (tmp_path / "unzipped").resolve()
    extract_fmu(fmu3, unzip)
    lib = next((unzip / "binaries" / "x86_64-linux").glob("*.so"))
    lib.unlink()
    (tmp_path / "build").mkdir()
    build_platform_binary(str(unzip), build_dir=str(tmp_path / "build"))
    assert lib.is_file()
    (unzip / ".niswarm-extracted").unlink()
    rebuilt = tmp_path / "rebuilt.fmu"
    create_zip_archive(str(rebuilt), str(unzip))
    signal = _input_signal(fmu2)
    r2 = fmpy.simulate_fmu(str(fmu2), stop_time=STOP, output_interval=H, input=signal)
    rr = fmpy.simulate_fmu(str(rebuilt), stop_time=STOP, output_interval=H, input=signal)
    for name in r2.dtype.names:  # another compiler command line: the same IEEE operations
        assert np.array_equal(r2[name], rr[name]), name


def test_fmus_info_reads_fmi3(twins: dict[str, tuple[Path, Path]]) -> None:
    fmu2, fmu3 = twins["controller"]
    i2, i3 = inspect_fmu(fmu2), inspect_fmu(fmu3)
    assert (i2.fmi_version, i3.fmi_version) == ("2.0", "3.0")
    assert i3.platforms == ("x86_64-linux",)
    assert i3.guid != i2.guid and i3.guid.startswith("{")  # the token hashes the FMI 3.0 description
    assert i3.source_files and "niswarm_fmi3.c" in i3.source_files
    def strip(ports: tuple) -> list:
        return [(p.name, p.value_reference, p.unit, p.start) for p in ports]

    for group in ("inputs", "outputs", "parameters"):
        assert strip(getattr(i3, group)) == strip(getattr(i2, group)), group
    assert {p.type for p in i3.inputs + i3.outputs + i3.parameters} == {"Float64"}
    assert i3.output_dependencies == i2.output_dependencies
    text = format_fmu_info(i3)
    assert "FMI        3.0 Co-Simulation" in text and "x86_64-linux" in text



def test_cli_builds_fmi3_and_info_reads_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from niswarm.orchestrator.cli import main

    assert main(["fmus", "build", "--fmi", "3", "--out", str(tmp_path)]) == 0
    paths = [Path(line.split("  sha256=")[0]) for line in capsys.readouterr().out.strip().splitlines()]
    assert sorted(p.name for p in paths) == ["double_integrator.fmu", "quadcopter.fmu", "sni_controller.fmu"]
    for path in paths:
        assert fmpy.read_model_description(str(path)).fmiVersion == "3.0"
        assert validate_fmu(str(path)) == []
    assert main(["fmus", "info", str(tmp_path / "sni_controller.fmu")]) == 0
    text = capsys.readouterr().out
    assert "3.0 Co-Simulation" in text and "u.x <- xi.x" in text and "sigma [1] = 20" in text
    with pytest.raises(SystemExit):
        main(["fmus", "build", "--fmi", "4", "--out", str(tmp_path)])


_ARRAY_MD = """<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="arrays" instantiationToken="{x}">
  <CoSimulation modelIdentifier="arrays"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <UInt64 name="n" valueReference="1" causality="structuralParameter" variability="fixed" start="4"/>
    <Float64 name="pos" valueReference="2" causality="input" start="1 2 3">
      <Dimension start="3"/>
    </Float64>
    <Float64 name="y" valueReference="3" causality="output">
      <Dimension valueReference="1"/>
    </Float64>
    <Int32 name="k" valueReference="4" causality="parameter" variability="fixed" start="7"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="2"/>
    <InitialUnknown valueReference="3"/>
  </ModelStructure>
</fmiModelDescription>
"""


def test_fmus_info_reads_fmi3_arrays_and_other_types(tmp_path: Path) -> None:
    fmu = tmp_path / "arrays.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        zf.writestr("modelDescription.xml", _ARRAY_MD)
    info = inspect_fmu(fmu)
    assert info.fmi_version == "3.0" and info.source_files == () and info.platforms == ()
    (pos,), (y,) = info.inputs, info.outputs
    assert (pos.type, pos.shape, pos.start) == ("Float64", (3,), "1 2 3")
    assert (y.shape, y.start) == (("n",), None)
    assert [(p.name, p.type, p.start) for p in info.parameters] == [("n", "UInt64", 4), ("k", "Int32", 7)]
    assert info.output_dependencies == (("y", ("pos",)),)
    text = format_fmu_info(info)
    assert "pos[3] = '1 2 3'" in text and "y[n]" in text
