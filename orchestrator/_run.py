"""One run end to end: scenario → system structure → FMUs → execution → results."""

from __future__ import annotations

import platform
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from niswarm.models import PlantKind, diagonal_blocks, plant_spec

from ._fmus import build_scenario_fmus
from .master._algorithm import AlgorithmKind, algorithm_for
from .master._execution import Execution, LoopPath, Manipulator, Observer, RunStatus, StatusKind
from .master._manipulators import PositionDelay, PositionNoise
from .master._observers import Progress, Recorder
from .master._structure import SystemStructure
from .results._metrics import compute_metrics
from .results._reader import RESULT_FILES
from .results._recording import Recording
from .results._writer import write_csv, write_json, write_npz
from .scenario._format import Plant, Scenario
from .scenario._load import LoadedScenario, load_scenario

__all__ = ["RunResult", "run_scenario", "with_plant"]


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    """What a run produced.

    Attributes:
        status: how it ended (``status.kind``, ``status.detail``, steps completed).
        out_dir: the run directory written, or None for a run in memory.
        recording: the time series (None when the execution never started).
        metrics: ``metrics.json``'s content (None when nothing was recorded).
        run_info: ``run.json``'s content.
        wall_time_s: wall time of the execution [s] (FMU build excluded).
        real_time_factor: simulated time / wall time.
        stage_times_s: wall time [s] of each stage: ``build`` (FMUs, from the build cache
            when unchanged), ``simulate`` (the execution: set-up and step loop), ``write``
            (the result files; 0 for a run in memory).
    """

    status: RunStatus
    out_dir: Path | None
    recording: Recording | None
    metrics: Mapping[str, Any] | None
    run_info: Mapping[str, Any]
    wall_time_s: float
    real_time_factor: float
    stage_times_s: Mapping[str, float] = field(default_factory=dict)

    @property
    def completed(self) -> bool:
        """Whether the run reached its end."""
        return self.status.kind is StatusKind.COMPLETED


def with_plant(scenario: Scenario, kind: PlantKind) -> Scenario:
    """The scenario with every built-in plant switched to ``kind``; parameter overrides the
    new kind does not have (e.g. ``mass`` for the double integrator) are dropped."""
    known = plant_spec(kind).parameter_names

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


def _loaded(scenario: LoadedScenario | Scenario | str | Path) -> LoadedScenario:
    if isinstance(scenario, LoadedScenario):
        return scenario
    if isinstance(scenario, Scenario):
        return LoadedScenario(scenario, Path.cwd() / "<scenario>", "")
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario)
    raise TypeError("'scenario' must be a LoadedScenario, a Scenario or a path "
                    f"(got {type(scenario).__name__})")


def run_scenario(scenario: LoadedScenario | Scenario | str | Path, *,
                 out_dir: Path | str | None = None, plant: PlantKind | None = None,
                 algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL, progress: bool = False,
                 observers: Sequence[Observer] = (), loop: LoopPath | None = None,
                 cache: bool = True, threads: int = 1) -> RunResult:
    """Build the FMUs a scenario needs, co-simulate it and return (and write) its results.

    Args:
        scenario: a loaded scenario, a :class:`Scenario` record (relative FMU paths then
            resolve against the current folder) or the path of a scenario file.
        out_dir: the run directory for ``results.npz``, ``results.csv``, ``metrics.json``,
            ``run.json`` and the built FMUs (``fmus/``); None: run in memory, write nothing.
        plant: run every built-in plant as this kind instead (overrides the scenario).
        algorithm: the master algorithm (default: sequential, the paper's base station).
        progress: show a progress line on stderr (only on a terminal).
        observers: added after the recorder (e.g. a test probe).
        loop: force a step loop (``LoopPath.PYTHON``: the reference path); None: the
            fastest one the run allows.  ``run.json`` records ``loop_path`` and why.
        threads: threads stepping disjoint sets of FMU instances (C loop only; results
            bit-identical to one thread; ``run.json`` records ``threads`` and why).
        cache: take unchanged FMUs from the per-user build cache (see
            :func:`niswarm.fmus.build_fmu`); False compiles them all.

    Returns:
        A :class:`RunResult`.  An FMU failure or Ctrl-C does not raise: what was recorded
        up to the last completed communication point is kept and ``status`` says what
        happened.

    Raises:
        ScenarioError: when ``scenario`` is a path to an invalid file.
        niswarm.fmus.FmuBuildError: when our FMUs cannot be built.
    """
    loaded = _loaded(scenario)
    sc = with_plant(loaded.scenario, plant) if plant else loaded.scenario
    loaded = LoadedScenario(sc, loaded.source, loaded.text)
    out = Path(out_dir) if out_dir is not None else None
    with tempfile.TemporaryDirectory(prefix="niswarm-run-") as scratch:
        fmu_dir = out / "fmus" if out is not None else Path(scratch) / "fmus"
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        build0 = time.perf_counter()
        fmus = build_scenario_fmus(sc, fmu_dir, cache=cache)
        build = time.perf_counter() - build0
        structure = SystemStructure.build(
            loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
            controller_fmu=fmus.controller.path if fmus.controller else None)
        recorder = Recorder(every=sc.outputs.record_every)
        all_observers = [recorder, *observers] + ([Progress()] if progress else [])
        workdir = Path(scratch) / "work"
        workdir.mkdir()
        execution = Execution(structure, workdir=workdir, algorithm=algorithm_for(algorithm),
                              observers=all_observers, manipulators=_manipulators(sc),
                              loop=loop, threads=threads)
        wall0 = time.perf_counter()
        status = execution.run()
        wall = time.perf_counter() - wall0
    simulated = status.steps_completed * structure.step
    rtf = simulated / wall if wall > 0 else float("inf")
    recording = recorder.recording()
    metrics = None
    if recording is not None and recording.t.size:
        events = [structure.time(k) for k in structure.event_steps]
        metrics = compute_metrics(recording, events=events) | {
            "complete": status.kind is StatusKind.COMPLETED}
    run_info = {
        "status": str(status), "scenario": sc.model_dump(mode="json"),
        "scenario_file": str(loaded.source), "seed": sc.seed,
        "algorithm": algorithm.value, "batched_fmi_calls": execution.batched,
        "loop_path": execution.loop_path.value, "loop_path_reason": execution.loop_path_reason,
        "threads": execution.threads, "threads_reason": execution.threads_reason,
        "versions": _versions(), "fmus": execution.fmu_hashes(),
        "wall_time_s": wall, "simulated_time_s": simulated, "real_time_factor": rtf,
        "steps_completed": status.steps_completed, "n_steps": structure.n_steps,
        "loop": _loop(structure)}
    write0 = time.perf_counter()
    if out is not None:
        _write(out, sc, recording, metrics, run_info)
    stages = {"build": build, "simulate": wall, "write": time.perf_counter() - write0}
    return RunResult(status, out, recording, metrics, run_info, wall, rtf, stages)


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


def _loop(s: SystemStructure) -> dict[str, Any]:
    """What the eigenvalue-loci plot needs: N(s) (one axis), sigma and every L_ii."""
    tf = s.realisation.to_transfer_function()
    blocks = diagonal_blocks(s.topology)
    return {"sigma": s.scenario.controller.sigma, "num": list(tf.num), "den": list(tf.den),
            "groups": [{"name": name, "agents": list(agents), "L_ii": block.tolist()}
                       for name, agents, block in zip(s.topology.group_names, s.topology.groups,
                                                      blocks)]}


def _write(out_dir: Path, sc: Scenario, rec: Recording | None,
           metrics: Mapping[str, Any] | None, run_info: Mapping[str, Any]) -> None:
    """Write this run's result files, remove any a previous run left that this one does
    not write (so no file describes another run), and write run.json last."""
    written: set[str] = set()
    if rec is not None and rec.t.size and metrics is not None:
        write_npz(out_dir / "results.npz", rec)
        written.add("results.npz")
        if sc.outputs.csv:
            write_csv(out_dir / "results.csv", rec)
            written.add("results.csv")
        write_json(out_dir / "metrics.json", metrics)
        written.add("metrics.json")
    for name in RESULT_FILES:
        if name != "run.json" and name not in written:
            (out_dir / name).unlink(missing_ok=True)
    write_json(out_dir / "run.json", run_info)
