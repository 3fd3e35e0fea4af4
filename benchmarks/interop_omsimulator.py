"""A niswarm export run by OMSimulator, compared with niswarm's schedules.

Run through ``benchmarks/interop_omsimulator.sh``, which builds OMSimulator and puts its
Python package on ``PYTHONPATH``.  For each scenario (double-integrator plants, the
first ``--duration`` seconds): ``niswarm export`` writes the SSP; OMSimulator runs it

* through its C API (``OMSimulator.Capi``: a weakly coupled system, one sub-model per
  exported instance, the exported connections and parameter values, fixed step = the
  communication step), positions read at every communication point;
* through its SSP importer (``OMSimulator.SSP(path).instantiate()``), when that accepts the
  file (reported either way);

and the positions are compared with niswarm's sequential and Jacobi runs.  Figures are
OMSimulator's; this script is not part of the test suite.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from niswarm.orchestrator import AlgorithmKind, PlantKind, load_scenario, run_scenario
from niswarm.orchestrator.export import ExportedSystem, ExportFormat, export_scenario

ROOT = Path(__file__).resolve().parents[1]
DI = PlantKind.DOUBLE_INTEGRATOR


def _ok(status: object, what: str) -> None:
    if getattr(status, "name", str(status)) not in ("ok", "warning"):
        raise RuntimeError(f"OMSimulator: {what} returned {status}")


def run_capi(system: ExportedSystem, workdir: Path, *, model: str = "model") -> tuple[np.ndarray, float]:
    """Positions (n + 1, m, 3) at every communication point, and the stepping wall time.

    ``model`` names the OMSimulator model (unique per call: the SSP importer keeps its own)."""
    from OMSimulator import Capi

    _ok(Capi.setTempDirectory(str(workdir)), "setTempDirectory")
    _ok(Capi.newModel(model), "newModel")
    _ok(Capi.addSystem(f"{model}.root", 1), "addSystem (weakly coupled)")
    for inst in system.instances:
        _ok(Capi.addSubModel(f"{model}.root.{inst.name}", str(inst.fmu)), f"addSubModel {inst.name}")
    for c in system.connections:
        _ok(Capi.addConnection(f"{model}.root.{c.source}.{c.output}",
                               f"{model}.root.{c.target}.{c.input}"), f"addConnection {c}")
    n = round((system.stop_time - system.start_time) / system.step)
    _ok(Capi.setResultFile(model, str(workdir / "model_res.mat")), "setResultFile")
    _ok(Capi.setStartTime(model, system.start_time), "setStartTime")
    _ok(Capi.setStopTime(model, system.stop_time), "setStopTime")
    _ok(Capi.setFixedStepSize(f"{model}.root", system.step), "setFixedStepSize")
    _ok(Capi.instantiate(model), "instantiate")
    for inst in system.instances:
        for key, value in inst.parameters.items():
            _ok(Capi.setReal(f"{model}.root.{inst.name}.{key}", float(value)), f"setReal {key}")
    _ok(Capi.initialize(model), "initialize")
    refs = [f"{model}.root.{a}_plant.pos.{ax}" for a in system.agents for ax in "xyz"]
    out = np.zeros((n + 1, len(refs)))
    t0 = time.perf_counter()
    for k in range(n + 1):
        if k:
            _ok(Capi.stepUntil(model, system.start_time + k * system.step), f"stepUntil {k}")
        out[k] = [Capi.getReal(r)[0] for r in refs]
    wall = time.perf_counter() - t0
    Capi.terminate(model)
    Capi.delete(model)
    return out.reshape(n + 1, -1, 3), wall


def _equal_mask(y: np.ndarray, ref: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """(n, m, 3) where OMSimulator's value equals niswarm's at the same point."""
    close = np.abs(y - ref).max(axis=(1, 2)) <= tol
    return np.broadcast_to(close[:, None, None], y.shape)


def _alignment(y: np.ndarray, ref: np.ndarray, tol: float = 1e-12) -> tuple[int, int]:
    """(points equal to niswarm's at the same k, points equal to niswarm's at k + 1)."""
    same = np.abs(y - ref).max(axis=(1, 2)) <= tol
    ahead = np.zeros_like(same)
    ahead[:-1] = np.abs(y[:-1] - ref[1:]).max(axis=(1, 2)) <= tol
    return int(same.sum()), int((ahead & ~same).sum())


def try_ssp(path: Path) -> str:
    """Whether OMSimulator's SSP importer instantiates the exported file."""
    try:
        from OMSimulator import SSP

        model = SSP(str(path))
        inst = model.instantiate()
        inst.initialize()
        inst.stepUntil(0.1)
        return "SSP importer: instantiated, initialised and stepped to 0.1 s"
    except Exception as exc:  # noqa: BLE001 - report OMSimulator's refusal, whatever it is
        return f"SSP importer: {type(exc).__name__}: {exc}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=None)
    parser.add_argument("--scenarios", nargs="+", default=["exp1", "exp2"])
    parser.add_argument("--duration", type=float, default=10.0)
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="niswarm-oms-"))
    work.mkdir(parents=True, exist_ok=True)
    from OMSimulator import Capi

    print(f"# OMSimulator {Capi.getVersion()}; double integrators, first {args.duration:g} s, h = 0.01 s")
    for name in args.scenarios:
        text = (ROOT / "scenarios" / f"{name}.toml").read_text().replace(
            "duration = 40.0", f"duration = {args.duration!r}")
        path = work / f"{name}.toml"
        path.write_text(text)
        loaded = load_scenario(path)
        result = export_scenario(loaded, out_dir=work / name, plant=DI, formats=(ExportFormat.SSP,))
        seq = run_scenario(loaded, plant=DI)
        jac = run_scenario(loaded, plant=DI, algorithm=AlgorithmKind.JACOBI)
        (work / name / "oms").mkdir(exist_ok=True)
        y, wall = run_capi(result.system, work / name / "oms", model=f"capi_{name}")
        print(f"{name}: OMSimulator C API: max |y - niswarm sequential| = "
              f"{np.abs(y - seq.recording.y).max():.2e} m, max |y - niswarm Jacobi| = "
              f"{np.abs(y - jac.recording.y).max():.2e} m; stepping wall {wall:.2f} s "
              f"(niswarm sequential {seq.wall_time_s:.2f} s)")
        same, ahead = _alignment(y, seq.recording.y)
        print(f"{name}: against niswarm sequential point by point: {same} points equal to "
              f"{np.abs(y - seq.recording.y)[_equal_mask(y, seq.recording.y)].max():.1e} m, "
              f"{ahead} points where OMSimulator's stepUntil(t_k) stopped one step later "
              f"(they equal niswarm's y(t_(k+1)))")
        print(f"{name}: {try_ssp(result.ssp)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
