"""Run behaviour: reproducibility, interruption, failures, CLI."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest
from run_helpers import SCENARIOS, StopAt, variant

from niswarm.orchestrator import (
    PlantKind,
    Scenario,
    ScenarioError,
    load_scenario,
    run_scenario,
)
from niswarm.orchestrator.cli import main

DI = PlantKind.DOUBLE_INTEGRATOR


def test_same_seed_gives_bit_identical_results(tmp_path: Path) -> None:
    loaded = load_scenario(SCENARIOS / "exp2.toml")
    a = run_scenario(loaded, out_dir=tmp_path / "a", progress=False)
    b = run_scenario(loaded, out_dir=tmp_path / "b", progress=False)
    da, db = np.load(a.out_dir / "results.npz"), np.load(b.out_dir / "results.npz")
    assert sorted(da.files) == sorted(db.files)
    for key in da.files:
        assert np.array_equal(da[key], db[key]), key  # bitwise (no tolerance)
    run = json.loads((a.out_dir / "run.json").read_text())
    assert run["seed"] == 0 and run["status"] == "completed"
    assert len(run["fmus"]) == 2 and all(len(h) == 64 for h in run["fmus"].values())


def test_interrupted_run_keeps_results_up_to_the_last_step(tmp_path: Path) -> None:
    loaded = load_scenario(SCENARIOS / "exp1.toml")
    result = run_scenario(loaded, out_dir=tmp_path / "int", plant=DI, progress=False,
                          observers=[StopAt(1234)])
    run = json.loads((tmp_path / "int" / "run.json").read_text())
    assert run["status"].startswith("interrupted") and "t = 12.34 s" in run["status"]
    data = np.load(tmp_path / "int" / "results.npz")
    # points k = 0..1234 were exchanged and recorded before the interrupt
    assert data["t"].shape == (1235,) and data["t"][-1] == pytest.approx(12.34, abs=1e-12)
    assert np.isfinite(data["y"]).all()
    metrics = json.loads((tmp_path / "int" / "metrics.json").read_text())
    assert metrics["complete"] is False and len(metrics["segments"]) == 1
    assert str(result.status).startswith("interrupted")


def test_an_interrupt_does_not_clobber_a_previous_complete_run(tmp_path: Path) -> None:
    loaded = load_scenario(SCENARIOS / "exp1.toml")
    out = tmp_path / "same"
    run_scenario(loaded, out_dir=out, plant=DI, progress=False)
    assert np.load(out / "results.npz")["t"].size == 4001
    run_scenario(loaded, out_dir=out, plant=DI, progress=False, observers=[StopAt(10)])
    # the new (partial) results replace the old ones atomically: readable, and only temp-free files
    assert np.load(out / "results.npz")["t"].size == 11
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]


def test_unknown_port_mapping_fails_with_a_named_status(tmp_path: Path) -> None:
    text = (SCENARIOS / "exp1.toml").read_text()
    fmu_dir = tmp_path / "built"
    # build our controller FMU first, then name it as a "third-party" FMU with a bad mapping
    run_scenario(load_scenario(SCENARIOS / "exp1.toml"), out_dir=fmu_dir, plant=DI, progress=False)
    ctrl = next((fmu_dir / "fmus").glob("sni_controller*.fmu"))
    text = text.replace("[plant]", f'[controller.fmu]\npath = "{ctrl}"\nports = {{ "xi.x" = "in_x" }}\n\n[plant]')
    path = tmp_path / "bad-ports.toml"
    path.write_text(text)
    # validation names the mapped variable and the line ...
    with pytest.raises(ScenarioError, match=r"bad-ports.toml:\d+: controller.fmu.ports\[\"xi.x\"\].*'in_x'"):
        load_scenario(path)
    # ... and a record that skipped validation still fails at run time with a named status
    record = Scenario.model_validate(tomllib.loads(text))
    result = run_scenario(record, out_dir=tmp_path / "bad", plant=DI, progress=False)
    status = json.loads((tmp_path / "bad" / "run.json").read_text())["status"]
    assert status.startswith("failed") and "cf1.controller" in status and "'in_x'" in status
    assert result.recording is None


def test_cli_run_writes_every_result_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 2.0",
                                              "t_start = 25.0": "t_start = 1.0"})
    assert main(["run", str(path), "--plant", "double-integrator", "--out", str(tmp_path / "o")]) == 0
    assert "completed" in capsys.readouterr().out
    for name in ("results.npz", "results.csv", "metrics.json", "run.json"):
        assert (tmp_path / "o" / name).is_file()
    header = (tmp_path / "o" / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["time", "cf1.y.x", "cf1.y.y", "cf1.y.z"]
    rows = np.loadtxt(tmp_path / "o" / "results.csv", delimiter=",", skiprows=1)
    data = np.load(tmp_path / "o" / "results.npz")
    np.testing.assert_array_equal(rows[:, 0], data["t"])
    np.testing.assert_array_equal(rows[:, 1], data["y"][:, 0, 0])


class _FakeTerminal:
    """A text stream that says it is a terminal."""

    def __init__(self) -> None:
        self.parts: list[str] = []

    def isatty(self) -> bool:
        return True

    def write(self, text: str) -> None:
        self.parts.append(text)

    def flush(self) -> None: ...


def test_progress_line_on_a_terminal_only(tmp_path: Path) -> None:
    from niswarm.orchestrator import Progress

    path = variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 1.0",
                                              "t_start = 25.0": "t_start = 0.5"})
    term = _FakeTerminal()
    run_scenario(load_scenario(path), out_dir=tmp_path / "p", plant=DI, progress=False,
                 observers=[Progress(stream=term, interval=0.0)])
    text = "".join(term.parts)
    assert "t =     1.00 / 1.00 s" in text and "real-time factor" in text
    assert "completed" not in text and text.endswith("\n")  # the status is the summary's
    import io

    quiet = io.StringIO()  # not a TTY: nothing written
    run_scenario(load_scenario(path), out_dir=tmp_path / "q", plant=DI, progress=False,
                 observers=[Progress(stream=quiet, interval=0.0)])
    assert quiet.getvalue() == ""


def test_run_plots_include_eigenvalue_loci_from_run_json(tmp_path: Path) -> None:
    path = variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 1.0",
                                              "t_start = 25.0": "t_start = 0.5"})
    out = tmp_path / "plots-run"
    assert main(["run", str(path), "--plant", "double-integrator", "--out", str(out), "--quiet",
                 "--plots"]) == 0
    loop = json.loads((out / "run.json").read_text())["loop"]
    # Exp 1 by hand: ring cf1-cf2-cf3-cf4-cf1 (degree 2) plus pins on cf1 and cf3 (g = 1)
    expected = [[3, -1, 0, -1], [-1, 2, -1, 0], [0, -1, 3, -1], [-1, 0, -1, 2]]
    assert loop["groups"][0]["L_ii"] == expected
    assert (loop["num"], loop["den"], loop["sigma"]) == ([-1.0, -1.0], [1.0, 10.0], 20.0)
    for name in ("trajectories_xy", "xi_norm", "tracking_error", "eigenvalue_loci"):
        assert (out / "plots" / f"{name}.png").stat().st_size > 1000, name
        assert (out / "plots" / f"{name}.svg").is_file(), name


def test_a_failed_run_removes_the_previous_runs_results(tmp_path: Path) -> None:
    out = tmp_path / "again"
    run_scenario(load_scenario(SCENARIOS / "exp1.toml"), out_dir=out, plant=DI, progress=False)
    assert (out / "results.npz").is_file()
    notzip = tmp_path / "notzip.fmu"
    notzip.write_text("this is not an FMU")
    path = variant(tmp_path, "exp1", replace={"[plant]": f'[controller.fmu]\npath = "{notzip}"\n\n[plant]'})
    with pytest.raises(ScenarioError, match=r"controller.fmu.path: .*not a zip archive"):
        load_scenario(path)  # validation reads the FMU; a record that skipped it fails at run time
    record = Scenario.model_validate(tomllib.loads(path.read_text()))
    result = run_scenario(record, out_dir=out, plant=DI, progress=False)
    status = json.loads((out / "run.json").read_text())["status"]
    assert status.startswith("failed") and "not a zip archive" in status
    assert result.recording is None
    # no results.npz / metrics.json / results.csv from the earlier run beside this run.json
    assert sorted(p.name for p in out.iterdir() if p.is_file()) == ["run.json"]


def test_cli_reports_an_output_path_that_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", str(SCENARIOS / "exp1.toml"), "--plant", "double-integrator",
                 "--out", str(blocker), "--quiet"]) == 1
    assert "niswarm run:" in capsys.readouterr().err


def test_position_noise_is_seeded_gaussian_and_feeds_only_xi(tmp_path: Path) -> None:
    from niswarm.models import laplacians
    from niswarm.orchestrator.scenario import scenario_topology

    def run(seed: int, name: str) -> dict:
        path = variant(tmp_path, "exp1", filename=f"{name}.toml", replace={
            "seed = 0": f"seed = {seed}\n\n[measurement]\nposition_noise_std = 0.1"})
        result = run_scenario(load_scenario(path), out_dir=tmp_path / name, plant=DI, progress=False)
        assert str(result.status) == "completed"
        return dict(np.load(tmp_path / name / "results.npz"))

    a, b, c = run(7, "a"), run(7, "b"), run(8, "c")
    assert all(np.array_equal(a[k], b[k]) for k in a)  # same seed: bit-identical
    assert not np.array_equal(a["y"], c["y"])          # another seed: another run
    # recover the injected noise from what was recorded: xi = L_f (y + n - h) + L_tau r
    lap = laplacians(scenario_topology(load_scenario(SCENARIOS / "exp1.toml").scenario))
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    clean = np.einsum("ij,njd->nid", L_f, a["y"] - a["h"]) + np.einsum("ik,nkd->nid", L_tau, a["r"])
    noise = np.einsum("ij,njd->nid", np.linalg.inv(L_f), a["xi"] - clean)
    # 48,012 samples: the sample std is within ~0.3 % of 0.1 m (3 % allowed); mean ~ 0
    assert noise.std() == pytest.approx(0.1, rel=0.03)
    assert abs(noise.mean()) < 5 * 0.1 / np.sqrt(noise.size)


def test_link_delay_feeds_positions_from_d_steps_ago(tmp_path: Path) -> None:
    from niswarm.models import laplacians
    from niswarm.orchestrator.scenario import scenario_topology

    d = 5
    path = variant(tmp_path, "exp1", replace={"seed = 0": f"seed = 0\n\n[measurement]\ndelay_steps = {d}"})
    run_scenario(load_scenario(path, plant=DI), out_dir=tmp_path / "delay", plant=DI, progress=False)
    a = dict(np.load(tmp_path / "delay" / "results.npz"))
    lap = laplacians(scenario_topology(load_scenario(path, plant=DI).scenario))
    L_f, L_tau = lap.L_f.toarray(), lap.L_tau.toarray()
    k = np.arange(a["t"].size)
    y_seen = a["y"][np.maximum(k - d, 0)]  # the initial measurement is held for k < d
    xi = np.einsum("ij,njd->nid", L_f, y_seen - a["h"]) + np.einsum("ik,nkd->nid", L_tau, a["r"])
    np.testing.assert_allclose(a["xi"], xi, rtol=0, atol=1e-12)
    # a 50 ms latency is inside the sampled-data margin here: the formation still settles
    assert np.linalg.norm(a["e"][(a["t"] > 15) & (a["t"] < 25)], axis=2).max() < 0.01


def test_one_real_time_factor_defined_on_the_stepping_loop(tmp_path: Path) -> None:
    """Issue 11 polish: the summary and run.json report one real-time factor, simulated
    time / wall time of the stepping loop (what the progress line measures from on_start),
    not a second figure that includes instantiation."""
    path = variant(tmp_path, "exp1", replace={"duration = 40.0": "duration = 1.0",
                                              "t_start = 25.0": "t_start = 0.5"})
    result = run_scenario(load_scenario(path), out_dir=tmp_path / "rtf", plant=DI)
    info = json.loads((tmp_path / "rtf" / "run.json").read_text())
    assert 0.0 < info["loop_wall_time_s"] <= info["wall_time_s"]
    assert info["real_time_factor"] == info["simulated_time_s"] / info["loop_wall_time_s"]
    assert result.real_time_factor == info["real_time_factor"]
