"""``niswarm export``: what it writes, what it binds, what it refuses."""

from __future__ import annotations

import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu
from run_helpers import SCENARIOS, variant

from niswarm.orchestrator import load_scenario
from niswarm.orchestrator.cli import main
from niswarm.orchestrator.export import (
    BASE_STATION_INSTANCE,
    ExportRefused,
    export_scenario,
    unexportable,
)

OSP = "{http://opensimulationplatform.com/MSMI/OSPSystemStructure}"


@pytest.fixture(scope="module")
def exp2_all(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("exp2-export")
    assert main(["export", str(SCENARIOS / "exp2.toml"), "--format", "all", "--out", str(out)]) == 0
    return out


def test_all_formats_are_written(exp2_all: Path) -> None:
    assert (exp2_all / "exp2.ssp").is_file()
    assert (exp2_all / "osp" / "OspSystemStructure.xml").is_file()
    for fmu in ("base_station.fmu", "quadcopter.fmu", "sni_controller.fmu"):
        assert (exp2_all / "osp" / fmu).is_file()
    assert validate_fmu(str(exp2_all / "exp2_container.fmu")) == []
    assert validate_fmu(str(exp2_all / "fmus" / "base_station.fmu")) == []


def test_the_ssd_is_valid_ssp_and_binds_every_instance(exp2_all: Path) -> None:
    ssd = read_ssd(str(exp2_all / "exp2.ssp"), validate=True)  # against the SSP 1.0 schema
    elements = {e.name: e for e in ssd.system.elements}
    assert set(elements) == {BASE_STATION_INSTANCE} | {f"cf{i}_{r}" for i in range(1, 7)
                                                       for r in ("plant", "controller")}
    assert len(ssd.system.connections) == 6 * 9
    loaded = load_scenario(SCENARIOS / "exp2.toml")
    by_name = {a.name: a for a in loaded.scenario.agents}

    def bound(name: str) -> dict[str, float]:
        return {p.name: float(p.value) for b in elements[name].parameterBindings
                for s in b.parameterValues for p in s.parameters}

    for agent, spec in by_name.items():
        plant = bound(f"{agent}_plant")
        assert [plant[f"init_pos.{ax}"] for ax in "xyz"] == list(spec.position)
        assert [plant[f"init_vel.{ax}"] for ax in "xyz"] == list(spec.velocity)
        assert plant["integration_step"] == loaded.scenario.simulation.integration_step
        assert bound(f"{agent}_controller")["sigma"] == loaded.scenario.controller.sigma
    station = bound(BASE_STATION_INSTANCE)
    assert station["link.cf2.cf6"] == -1.0 and station["T2.t_start"] == 25.0
    # the communication step: libcosim's annotation of the default experiment
    text = zipfile.ZipFile(exp2_all / "exp2.ssp").read("SystemStructure.ssd").decode()
    assert 'baseStepSize="0.01"' in text and 'stopTime="40.0"' in text


def test_the_osp_structure_names_every_simulator(exp2_all: Path) -> None:
    root = ET.parse(exp2_all / "osp" / "OspSystemStructure.xml").getroot()
    assert root.find(f"{OSP}BaseStepSize").text == "0.01"
    sims = root.findall(f"{OSP}Simulators/{OSP}Simulator")
    assert len(sims) == 13 and all((exp2_all / "osp" / s.get("source")).is_file() for s in sims)
    assert len(root.findall(f"{OSP}Connections/{OSP}VariableConnection")) == 54


def test_bumpless_start_binds_the_controller_state(tmp_path: Path) -> None:
    path = variant(tmp_path, "exp1", replace={"sigma = 20.0": 'sigma = 20.0\nstart = "bumpless"'})
    result = export_scenario(path, out_dir=tmp_path / "x", formats=("ssp",))
    params = result.system.instance("cf1_controller").parameters
    assert {"init_xc.x[1]", "init_xc.y[1]", "init_xc.z[1]"} <= set(params)
    assert any(v != 0.0 for k, v in params.items() if k.startswith("init_xc"))


def test_noise_and_delay_are_refused_by_name(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    path = variant(tmp_path, "exp1", replace={
        "[outputs]": "[measurement]\nposition_noise_std = 0.01\ndelay_steps = 2\n\n[outputs]"})
    reasons = unexportable(load_scenario(path).scenario)
    assert len(reasons) == 2
    assert "position_noise_std" in reasons[0] and "delay_steps" in reasons[1]
    with pytest.raises(ExportRefused):
        export_scenario(path, out_dir=tmp_path / "x")
    assert not (tmp_path / "x").exists()  # refused before anything is built or written
    assert main(["export", str(path), "--out", str(tmp_path / "y")]) == 2
    err = capsys.readouterr().err
    assert "position_noise_std" in err and "delay_steps" in err


def test_a_bad_format_is_a_usage_error(capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["export", str(SCENARIOS / "exp1.toml"), "--format", "fmux"])
    assert exc.value.code == 2
    assert "'--format' takes" in capsys.readouterr().err


def test_radio_wind_and_estimator_are_refused_by_name(tmp_path: Path) -> None:
    path = variant(tmp_path, "exp1", replace={
        '[plant]\nmodel = "quadcopter"': '[plant]\nparameters = { drag_xy = 0.1, drag_z = 0.1 }\nmodel = "quadcopter"',
        "[outputs]": (
        '[radio]\nloss = "bernoulli"\nloss_probability = 0.1\n\n'
        "[wind]\nmean = [1.0, 0.0, 0.0]\n\n"
        '[estimator]\nkind = "command-kalman"\nfix_std = 0.01\n\n[outputs]')})
    reasons = unexportable(load_scenario(path).scenario)
    assert sorted(r.split(" ")[0] for r in reasons) == ["estimator.kind", "radio", "wind"]
