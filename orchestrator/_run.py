"""One run end to end: build FMUs, assemble the system, execute, write the results."""

from __future__ import annotations

import platform
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import numpy as np

from niswarm.models import diagonal_blocks

from ._algorithm import AlgorithmKind, algorithm_for
from ._execution import Execution, Manipulator, Observer, RunStatus, StatusKind
from ._load import LoadedScenario
from ._manipulators import PositionDelay, PositionNoise
from ._metrics import compute_metrics
from ._observers import Progress, Recorder, Recording
from ._plant_names import plant_parameter_names
from ._results import RESULT_FILES, write_csv, write_json, write_npz
from ._scenario import Plant, PlantKind, Scenario
from ._supply import build_scenario_fmus
from ._system import SystemStructure

__all__ = ["RunResult", "run_scenario", "with_plant"]


@dataclass(frozen=True, slots=True)
class RunResult:
    out_dir: Path
    status: RunStatus
    recording: Recording | None
    wall_time_s: float
    real_time_factor: float


def with_plant(scenario: Scenario, kind: PlantKind) -> Scenario:
    """The scenario with every built-in plant switched to ``kind``; parameter overrides the
    new kind does not have (e.g. ``mass`` for the double integrator) are dropped."""
    known = plant_parameter_names(kind)

    def switch(plant: Plant) -> Plant:
        if plant.fmu is not None:
            return plant
        kept = {k: v for k, v in plant.parameters.items() if k in known}
        return plant.model_copy(update={"model": kind, "parameters": kept})

    agents = tuple(a.model_copy(update={"plant": switch(a.plant)}) if a.plant else a
                   for a in scenario.agents)
    return scenario.model_copy(update={"plant": switch(scenario.plant), "agents": agents})


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("niswarm", "fmpy", "casadi", "numpy", "scipy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def run_scenario(loaded: LoadedScenario, out_dir: Path, *, plant: PlantKind | None = None,
                 algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL,
                 progress: bool = True, observers: Sequence[Observer] = ()) -> RunResult:
    """Run ``loaded`` and write results.npz, results.csv, metrics.json and run.json to ``out_dir``.

    ``observers`` are added after the recorder (e.g. a manipulator or a test probe).
    Never raises for an FMU failure or Ctrl-C: what was recorded up to the last completed
    communication point is written and ``run.json["status"]`` says what happened.
    """
    scenario = with_plant(loaded.scenario, plant) if plant else loaded.scenario
    loaded = LoadedScenario(scenario, loaded.source, loaded.text)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmus = build_scenario_fmus(scenario, out_dir / "fmus")
    structure = SystemStructure.build(
        loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
        controller_fmu=fmus.controller.path if fmus.controller else None)
    recorder = Recorder(every=scenario.outputs.record_every)
    observers = [recorder, *observers] + ([Progress()] if progress else [])
    wall0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="niswarm-fmus-") as workdir:
        execution = Execution(structure, workdir=Path(workdir), algorithm=algorithm_for(algorithm),
                              observers=observers, manipulators=_manipulators(scenario))
        status = execution.run()
        hashes = {str(unit.path): unit.sha256 for unit in execution.units.values()}
        batched = execution.batched
    wall = time.perf_counter() - wall0
    simulated = status.steps_completed * structure.step
    rtf = simulated / wall if wall > 0 else float("inf")
    recording = recorder.recording()
    _write(out_dir, structure, recording, status)
    write_json(out_dir / "run.json", {
        "status": str(status), "scenario": scenario.model_dump(mode="json"),
        "scenario_file": str(loaded.source), "seed": scenario.seed,
        "algorithm": algorithm.value, "batched_fmi_calls": batched,
        "versions": _versions(), "fmus": hashes,
        "wall_time_s": wall, "simulated_time_s": simulated, "real_time_factor": rtf,
        "steps_completed": status.steps_completed, "n_steps": structure.n_steps,
        "loop": _loop(structure)})
    return RunResult(out_dir, status, recording, wall, rtf)


def _manipulators(scenario: Scenario) -> list[Manipulator]:
    """The scenario's measurement model, sensor noise then link delay; randomness only
    from a Generator seeded by the scenario's ``seed``."""
    m = scenario.measurement
    out: list[Manipulator] = []
    if m.position_noise_std > 0.0:
        out.append(PositionNoise(std=m.position_noise_std, rng=np.random.default_rng(scenario.seed)))
    if m.delay_steps > 0:
        out.append(PositionDelay(steps=m.delay_steps))
    return out


def _loop(s: SystemStructure) -> dict:
    """What the eigenvalue-loci plot needs: N(s) (one axis), sigma and every L_ii."""
    tf = s.realisation.to_transfer_function()
    blocks = diagonal_blocks(s.topology)
    return {"sigma": s.scenario.controller.sigma, "num": list(tf.num), "den": list(tf.den),
            "groups": [{"name": name, "agents": list(agents), "L_ii": block.tolist()}
                       for name, agents, block in zip(s.topology.group_names, s.topology.groups,
                                                      blocks)]}


def _write(out_dir: Path, s: SystemStructure, rec: Recording | None, status: RunStatus) -> None:
    """Write this run's result files and remove any a previous run left that this one
    does not write (so no file describes another run)."""
    written = set()
    if rec is not None and rec.t.size:
        written = _write_recording(out_dir, s, rec, status)
    for name in RESULT_FILES:
        if name != "run.json" and name not in written:
            (out_dir / name).unlink(missing_ok=True)


def _write_recording(out_dir: Path, s: SystemStructure, rec: Recording, status: RunStatus) -> set[str]:
    names, targets = s.agent_names, s.topology.targets
    write_npz(out_dir / "results.npz", rec, agents=names, groups=[a.group for a in s.agents],
              group_names=s.topology.group_names, targets=targets)
    if s.scenario.outputs.csv:
        write_csv(out_dir / "results.csv", rec, agents=names, targets=targets)
    events = [s.time(k) for k in s.event_steps]
    write_json(out_dir / "metrics.json", compute_metrics(rec, agents=names, events=events)
               | {"complete": status.kind is StatusKind.COMPLETED})
    return {"results.npz", "metrics.json"} | ({"results.csv"} if s.scenario.outputs.csv else set())
