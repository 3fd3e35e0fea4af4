"""One run end to end: scenario → system structure → FMUs → execution → results."""

from __future__ import annotations

import contextlib
import enum
import functools
import platform
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from niswarm.models import PlantKind, SetpointInterface, attitude_command_limits, group_indices, plant_spec

from ._fmus import ScenarioFmus, build_estimator_fmu, build_scenario_fmus
from ._rescue import rescued
from ._scratch import run_scratch
from .master import (
    AlgorithmKind,
    Execution,
    FmuUnitCache,
    InterruptLatch,
    LoopPath,
    Observer,
    Progress,
    Recorder,
    RunStatus,
    StatusKind,
    SystemStructure,
    algorithm_for,
    interrupted_status,
    terminate_as_interrupt,
)
from .results import (
    CommandLimits,
    MetricsContext,
    Recording,
    SpooledRecording,
    StagedRun,
    compute_metrics,
    compute_metrics_chunked,
    csv_wanted,
    mapped_recording,
    merge_stage_metrics,
    write_csv,
    write_csv_spooled,
    write_json,
    write_npz,
    write_npz_spooled,
)
from .scenario import (
    EstimatorKind,
    LoadedScenario,
    Problem,
    ProblemKind,
    Scenario,
    ScenarioError,
    load_scenario,
    stability_problems,
    with_plant,
)
from .stages import FEATURES, BuildContext, Feature, RandomStream, build_stages, stream_generator

__all__ = ["RunResult", "run_scenario"]

INTERRUPT_GRACE_S = 3.0  # [s] default of run_scenario(interrupt_grace=...)


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    """What a run produced.

    Attributes:
        status: how it ended (``status.kind``, ``status.detail``, steps completed).
        out_dir: the run directory written, or None for a run in memory.
        recording: the time series (None when the execution never started); with
            ``out_dir`` its arrays are ``results.npz`` mapped from the file (read-only: the
            recording streamed to disk as the run went, memory bounded at any duration).
        metrics: ``metrics.json``'s content (None when nothing was recorded).
        run_info: ``run.json``'s content.
        wall_time_s: wall time of the execution [s] (FMU build excluded).
        real_time_factor: simulated time / wall time of the stepping loop (instantiation
            excluded; the progress line shows the same figure as the run goes).
        stage_times_s: wall time [s] of each stage: ``check`` (the scenario loaded when given
            as a path, and its stability certificate unless ``allow_unstable``), ``build``
            (FMUs, from the build cache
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


def _versions() -> dict[str, str]:
    """The versions ``run.json`` records (a fresh dict; the metadata is read once per process)."""
    return dict(_installed_versions())


@functools.cache
def _installed_versions() -> tuple[tuple[str, str], ...]:
    """Python's and the packages' versions: reading the package metadata costs ≈ 6 ms, a few
    per cent of a short sweep case, and the installed versions do not change under a running
    process (a reinstall takes effect in the next one, as the imported code does)."""
    out = [("python", platform.python_version())]
    for dist in ("niswarm", "fmpy", "casadi", "numpy", "scipy"):
        try:
            out.append((dist, metadata.version(dist)))
        except metadata.PackageNotFoundError:
            out.append((dist, "not installed"))
    return tuple(out)


def _loaded(scenario: LoadedScenario | Scenario | str | Path, allow_unstable: bool) -> LoadedScenario:
    if isinstance(scenario, LoadedScenario):
        return scenario
    if isinstance(scenario, Scenario):
        return LoadedScenario(scenario, Path.cwd() / "<scenario>", "")
    if isinstance(scenario, (str, Path)):
        return load_scenario(scenario, allow_unstable=allow_unstable)
    raise TypeError("'scenario' must be a LoadedScenario, a Scenario or a path "
                    f"(got {type(scenario).__name__})")


def _refuse_unstable(loaded: LoadedScenario) -> None:
    """The certificate's sampled-data check: raise when it says the run diverges."""
    found = stability_problems(loaded.scenario)
    if found:
        raise ScenarioError([Problem(str(loaded.source), path, message, None, ProblemKind.UNSTABLE)
                             for path, message in found])


_E = TypeVar("_E", bound=enum.Enum)


def _enum_option(kind: type[_E], value: object, name: str) -> _E:
    """``value`` as a member of ``kind`` (a member or its string), or a ValueError naming it."""
    try:
        return kind(value)
    except ValueError:
        choices = ", ".join(repr(member.value) for member in kind)
        raise ValueError(f"'{name}' must be one of {choices} (got {value!r})") from None


def run_scenario(scenario: LoadedScenario | Scenario | str | Path, *,
                 out_dir: Path | str | None = None, plant: PlantKind | None = None,
                 algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL, progress: bool = False,
                 observers: Sequence[Observer] = (), allow_unstable: bool = False,
                 fmus: ScenarioFmus | None = None, loop: LoopPath | None = None,
                 cache: bool = True, threads: int | None = None, features: Sequence[Feature] = FEATURES,
                 interrupt_grace: float = INTERRUPT_GRACE_S,
                 units: FmuUnitCache | None = None) -> RunResult:
    """Build the FMUs a scenario needs, co-simulate it and return (and write) its results.

    Args:
        scenario: a loaded scenario, a :class:`Scenario` record (relative FMU paths then
            resolve against the current folder) or the path of a scenario file.
        out_dir: the run directory for ``results.npz``, ``results.csv``, ``metrics.json``,
            ``run.json`` and the built FMUs (``fmus/``); None: run in memory, write nothing.
            The run is written into a staging folder beside it and published in one step,
            replacing a previous run directory there as a whole (``docs/orchestrator.md``).
        plant: run every built-in plant as this kind instead (overrides the scenario).
        algorithm: the master algorithm (default: sequential, the paper's base station).
        progress: show a progress line on stderr (only on a terminal).
        observers: added after the recorder (e.g. a test probe).
        allow_unstable: run even when the stability certificate says the sampled-data
            loop diverges at this communication step (refused by default).
        fmus: prebuilt FMUs for exactly ``scenario_requests(scenario)`` (after ``plant``),
            e.g. built once for a whole sweep; None: build them (into ``out_dir/fmus``).
        loop: force a step loop (``LoopPath.PYTHON``: the reference path); None: the
            fastest one the run allows.  ``run.json`` records ``loop_path`` and why.
        cache: take unchanged FMUs from the per-user build cache (see
            :func:`niswarm.fmus.build_fmu`); False compiles them all.
        threads: threads stepping disjoint sets of FMU instances (C loop only; results
            bit-identical to one thread; ``run.json`` records ``threads`` and why); None:
            one per core from ``AUTO_THREADS_MIN_AGENTS`` (64) agents up, else one.
        features: the registry the run builds its stages from, in chain order (default
            :data:`niswarm.orchestrator.stages.FEATURES`; add a stage of your own with
            ``(*FEATURES, Feature(...))``, docs/extending.md).
        interrupt_grace: seconds the main thread may stay inside native code (an in-process
            FMU call) after Ctrl-C or SIGTERM; then the points saved so far are published as
            ``interrupted`` and the process ends with exit code 130 (docs/orchestrator.md).
        units: FMU files opened by earlier runs of this process (the cases of one sweep
            task share one); None: every FMU is opened (extracted) for this run.

    Returns:
        A :class:`RunResult`.  An FMU failure (a crash or hang of an out-of-process FMU
        too), Ctrl-C or SIGTERM during the simulation does not raise: what was recorded up
        to the last completed communication point is kept and ``status`` says what
        happened.

    Raises:
        ScenarioError: when ``scenario`` is a path to an invalid file, or the certificate
            says the run diverges and ``allow_unstable`` is False.
        niswarm.fmus.FmuBuildError: when our FMUs cannot be built.
        RunFolderError: (an OSError) when ``out_dir`` is a file or a non-empty folder that
            is not a run directory.
        KeyboardInterrupt: on Ctrl-C or SIGTERM while the FMUs are built or the results
            written; nothing is published then and ``out_dir`` is left as it was.
    """
    if not interrupt_grace > 0:
        raise ValueError(f"'interrupt_grace' must be > 0 (got {interrupt_grace})")
    check0 = time.perf_counter()
    plant = None if plant is None else _enum_option(PlantKind, plant, "plant")
    algorithm = _enum_option(AlgorithmKind, algorithm, "algorithm")
    with contextlib.ExitStack() as stack:
        # SIGTERM like Ctrl-C, temp folders removed, and no interrupt lost (docs/orchestrator.md)
        latch = stack.enter_context(terminate_as_interrupt())
        # The certificate depends on the plant (a quadcopter's inner loop): check the scenario
        # as it will run, after the ``plant`` override.
        loaded = _loaded(scenario, allow_unstable or plant is not None)
        # certified by its validation already (the IMU seeds do not enter the certificate)
        certified = plant in loaded.certified
        sc = _with_imu_seeds(with_plant(loaded.scenario, plant) if plant else loaded.scenario)
        loaded = LoadedScenario(sc, loaded.source, loaded.text)
        if not allow_unstable and not certified:
            _refuse_unstable(loaded)
        check = time.perf_counter() - check0
        out = Path(out_dir) if out_dir is not None else None
        scratch = stack.enter_context(run_scratch())  # stale ones of killed runs removed first
        stage = stack.enter_context(StagedRun(out)) if out is not None else None
        fmu_dir = (stage.path if stage is not None else scratch) / "fmus"
        if out is not None:
            _reuse_fmus(out / "fmus", fmu_dir)
        build0 = time.perf_counter()
        if fmus is None:
            fmus = build_scenario_fmus(sc, fmu_dir, cache=cache)
        if fmus.estimator is None:  # e.g. FMUs prebuilt for a sweep: the estimator here
            fmus = replace(fmus, estimator=build_estimator_fmu(sc, fmu_dir, cache=cache))
        build = time.perf_counter() - build0
        structure = SystemStructure.build(
            loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
            controller_fmu=fmus.controller.path if fmus.controller else None,
            estimator_fmu=fmus.estimator.path if fmus.estimator else None)
        # a run with a folder streams its recording there in chunks (bounded memory)
        recorder = Recorder(every=sc.outputs.record_every,
                            spool=stage.path / ".recording" if stage is not None else None)
        # the latch's observer last: a swallowed interrupt stops the run after a point every
        # other observer has
        all_observers = ([recorder, *observers] + ([Progress()] if progress else [])
                         + [latch.observer()])
        workdir = scratch / "work"
        workdir.mkdir()
        stages = build_stages(BuildContext(sc, structure, scratch / "stages"), tuple(features))
        execution = Execution(structure, workdir=workdir, algorithm=algorithm_for(algorithm),
                              observers=all_observers, stages=stages, loop=loop, threads=threads,
                              units=units)
        latch.check()  # interrupted (and the exception swallowed) during the check or build
        tail = _Tail(loaded, algorithm, structure, execution, recorder, stages, stage, scratch)
        wall0 = time.perf_counter()
        with rescued(tail.saved, lambda st: tail.publish(st, time.perf_counter() - wall0),
                     interrupt_grace):  # an FMU's exit(), a hang after a signal: docs/orchestrator.md
            raw = execution.run()
        status = _settled(raw, latch, structure)
        wall = time.perf_counter() - wall0
        recording, spooled, metrics, run_info, rtf = tail.results(status, wall)
        write0 = time.perf_counter()
        if stage is not None:
            try:
                recording = _write(stage.path, sc, recording, metrics, run_info, spooled) or recording
            except Exception:  # an interrupt a writer turned into another error (np.savez's
                latch.check()  # zipfile: ValueError "Can't close the ZIP file") is one
                raise
            latch.check()  # interrupted (and the exception swallowed) while writing
            stage.publish()
        stages = {"check": check, "build": build, "simulate": wall, "write": time.perf_counter() - write0}
    return RunResult(status, out, recording, metrics, run_info, wall, rtf, stages)


@dataclass(frozen=True, slots=True, eq=False)
class _Tail:
    """What the end of a run reads: from the main thread, or from a rescue (``_rescue.py``)."""

    loaded: LoadedScenario
    algorithm: AlgorithmKind
    structure: SystemStructure
    execution: Execution
    recorder: Recorder
    stages: Sequence[object]
    stage: StagedRun | None
    scratch: Path

    def results(self, status: RunStatus, wall: float
                ) -> tuple[Recording | None, SpooledRecording | None, dict[str, Any] | None,
                           dict[str, Any], float]:
        """(recording, its spool when streamed, metrics, run_info, real-time factor) for
        ``status``."""
        sc, structure, execution, stage = self.loaded.scenario, self.structure, self.execution, self.stage
        simulated = status.steps_completed * structure.step
        loop_wall = execution.loop_wall_time_s  # the one real-time factor: loop only
        rtf = simulated / loop_wall if loop_wall > 0 else float("inf")
        spooled = self.recorder.spooled()  # the streamed recording, mapped once
        recording = spooled.mapped() if spooled is not None else self.recorder.recording()
        metrics = _metrics(sc, structure, recording, self.stages, status, spooled, self.scratch / "metrics")
        hashes = execution.fmu_hashes()
        if stage is not None:  # built FMUs are published into out/fmus
            hashes = {_moved(p, stage.path, stage.out): h for p, h in hashes.items()}
        run_info = {
            "status": str(status), "status_kind": status.kind.value,
            "status_cause": status.cause.value if status.cause else None,
            "scenario": sc.model_dump(mode="json"),
            "scenario_file": str(self.loaded.source), "seed": sc.seed,
            "algorithm": self.algorithm.value, "communication_mode": sc.communication.mode.value,
            "batched_fmi_calls": execution.batched,
            "loop_path": execution.loop_path.value,
            "loop_path_reason": execution.loop_path_reason,
            "loop_path_reasons": list(execution.plan.reasons),
            "threads": execution.threads, "threads_reason": execution.threads_reason,
            "versions": _versions(), "fmus": hashes,
            "wall_time_s": wall, "loop_wall_time_s": loop_wall, "simulated_time_s": simulated,
            "real_time_factor": rtf,
            "steps_completed": status.steps_completed, "n_steps": structure.n_steps,
            "loop": _loop(structure)}
        for st in self.stages:
            info = getattr(st, "run_info", None)
            if callable(info):
                run_info |= info()
        return recording, spooled, metrics, run_info, rtf

    def publish(self, status: RunStatus, wall: float) -> None:
        """Write and publish the run with ``status`` (a rescue's: ``_rescue.py``)."""
        self.recorder.on_end(status)  # the execution never ends: its buffered rows to the spool
        recording, spooled, metrics, run_info, _ = self.results(status, wall)
        if self.stage is not None:
            _write(self.stage.path, self.loaded.scenario, recording, metrics, run_info, spooled)
            self.stage.publish()

    def saved(self) -> tuple[int, float]:
        """(steps, time [s]) of the last point every observer has."""
        steps = self.execution.steps_saved
        return steps, self.structure.time(steps)


def _settled(status: RunStatus, latch: InterruptLatch, structure: SystemStructure) -> RunStatus:
    """The execution's status, ``interrupted`` when a signal arrived during it whose exception
    was swallowed after the last point the latch's observer saw (e.g. while the slaves were
    freed); every signal so far is then accounted for."""
    exc = latch.pending()
    latch.settle()
    if exc is None or status.kind is not StatusKind.COMPLETED:
        return status
    steps = status.steps_completed
    return interrupted_status(exc, steps, structure.time(steps))


def _reuse_fmus(previous: Path, fmu_dir: Path) -> None:
    """Copy the previous run's built FMUs into the new run's ``fmus/`` (the builder reuses
    an FMU whose model description is unchanged instead of compiling it again)."""
    if not previous.is_dir() or previous.is_symlink():
        return
    fmu_dir.mkdir(parents=True, exist_ok=True)
    for fmu in previous.glob("*.fmu"):
        if fmu.is_file() and not fmu.is_symlink():
            shutil.copy2(fmu, fmu_dir / fmu.name)


def _moved(path: str, staging: Path, out: Path) -> str:
    """``path`` as it will be once the staging folder is published as ``out``."""
    p = Path(path)
    return str(out / p.relative_to(staging)) if p.is_relative_to(staging) else path


def _command_limits(sc: Scenario, order: Sequence[str]) -> list[CommandLimits | None]:
    """Per agent (in ``order``), the limits the chain puts on the NI command (its defaults
    with the scenario's overrides): a built-in quadcopter's inner loop, a built-in crazyflie's
    attitude interface (the base station's tilt clamp and the radio's thrust cap); None for
    other plants and the crazyflie's velocity interface (there u is integrated into the
    velocity setpoint, not clipped)."""
    by_name = {a.name: a for a in sc.agents}
    out: list[CommandLimits | None] = []
    for name in order:
        plant = by_name[name].plant or sc.plant
        p = plant_spec(plant.model).parameter_defaults | plant.parameters if plant.fmu is None else {}
        if plant.fmu is None and plant.model is PlantKind.QUADCOPTER:
            out.append(CommandLimits(a_z_min=p["collective_thrust_min"] / p["mass"],
                                     a_z_max=p["collective_thrust_max"] / p["mass"],
                                     gravity=p["gravity"], tilt_max=p["tilt_max"]))
        elif (plant.fmu is None and plant.model is PlantKind.CRAZYFLIE
              and int(p["setpoint_interface"]) == SetpointInterface.ATTITUDE):
            lo, hi, tilt = attitude_command_limits(mass=p["mass"], thrust_max=p["thrust_max"],
                                                   tilt_max=p["base_tilt_max"])
            out.append(CommandLimits(a_z_min=lo, a_z_max=hi, gravity=p["gravity"], tilt_max=tilt))
        else:
            out.append(None)
    return out


def _metrics(sc: Scenario, structure: SystemStructure, recording: Recording | None,
             stages: Sequence[object], status: RunStatus, spooled: SpooledRecording | None,
             scratch: Path) -> dict[str, Any] | None:
    """``metrics.json``: the figures of the recording (in chunks from its spool when
    streamed: the same bits), then each stage's block."""
    if recording is None or not recording.t.size:
        return None
    failed_at = None
    if recording.failed_at is not None:
        failed_at = {a: float(t) for a, t in zip(recording.agents, recording.failed_at) if np.isfinite(t)}
    args = {"events": [structure.time(k) for k in structure.event_steps],
            "limits": _command_limits(sc, structure.agent_names), "failed_at": failed_at}
    figures = (compute_metrics(recording, **args) if spooled is None
               else compute_metrics_chunked(spooled, scratch=scratch, **args))
    metrics = figures | {"complete": status.kind is StatusKind.COMPLETED}
    context = MetricsContext(structure.agent_names, recording)
    return merge_stage_metrics(metrics, [block(context) for st in stages
                                         if callable(block := getattr(st, "metrics", None))])


_IMU_PLANTS = frozenset({PlantKind.QUADCOPTER, PlantKind.CRAZYFLIE})  # built-ins with imu.acc.*


def _with_imu_seeds(sc: Scenario) -> Scenario:
    """With the on-board estimator, or a crazyflie whose firmware reads a noisy gyroscope
    (``fw_gyro_noise = 1``), every built-in quadcopter and crazyflie gets the seed of its IMU
    noise (``imu_seed``) from the scenario's IMU stream, one per agent in file order."""
    noisy = any((a.plant or sc.plant).parameters.get("fw_gyro_noise", 0.0) == 1.0 for a in sc.agents)
    if sc.estimator.kind not in (EstimatorKind.IMU_KALMAN, EstimatorKind.CRAZYFLIE_EKF) and not noisy:
        return sc
    seeds = stream_generator(sc.seed, RandomStream.IMU).integers(0, 2**53, size=len(sc.agents))
    agents = []
    for agent, seed in zip(sc.agents, seeds):
        plant = agent.plant or sc.plant
        if plant.fmu is None and plant.model in _IMU_PLANTS:
            plant = plant.model_copy(update={"parameters": {**plant.parameters,
                                                            "imu_seed": float(seed)}})
            agent = agent.model_copy(update={"plant": plant})
        agents.append(agent)
    return sc.model_copy(update={"agents": tuple(agents)})


LOOP_DENSE_MAX_AGENTS = 256
"""Groups up to this size are written to ``run.json["loop"]`` as the dense ``L_ii`` (64 k
numbers); a larger group as ``L_ii_sparse`` (its non-zero entries): the dense block of a
2048-agent group made run.json 72 MB, of 16,384 agents 4.6 GB."""


def _loop(s: SystemStructure) -> dict[str, Any]:
    """What the eigenvalue-loci plot needs: N(s) (one axis), sigma and every L_ii (dense,
    or above :data:`LOOP_DENSE_MAX_AGENTS` agents ``L_ii_sparse``: ``size`` and the non-zero
    entries' ``rows``, ``cols``, ``values`` in row-major order)."""
    tf = s.realisation.to_transfer_function()
    groups = []
    for name, agents, ix in zip(s.topology.group_names, s.topology.groups, group_indices(s.topology)):
        block = s.L_f[ix][:, ix]
        if len(agents) <= LOOP_DENSE_MAX_AGENTS:
            groups.append({"name": name, "agents": list(agents), "L_ii": block.toarray().tolist()})
            continue
        coo = block.tocoo()
        keep = coo.data != 0
        rows, cols, values = coo.row[keep], coo.col[keep], coo.data[keep]
        order = np.lexsort((cols, rows))
        groups.append({"name": name, "agents": list(agents), "L_ii_sparse": {
            "size": len(agents), "rows": rows[order].tolist(), "cols": cols[order].tolist(),
            "values": values[order].tolist()}})
    return {"sigma": s.scenario.controller.sigma, "num": list(tf.num), "den": list(tf.den),
            "groups": groups}


def _write(out_dir: Path, sc: Scenario, rec: Recording | None,
           metrics: Mapping[str, Any] | None, run_info: Mapping[str, Any],
           spooled: SpooledRecording | None = None) -> Recording | None:
    """Write this run's result files into its (fresh, staging) folder, run.json last;
    a streamed recording is copied from its spool (then removed) and returned mapped from
    ``results.npz``."""
    out = None
    if rec is not None and rec.t.size and metrics is not None:
        if spooled is None:
            write_npz(out_dir / "results.npz", rec)
        else:
            write_npz_spooled(out_dir / "results.npz", spooled)
        if csv_wanted(sc.outputs.csv, rec):
            (write_csv(out_dir / "results.csv", rec) if spooled is None
             else write_csv_spooled(out_dir / "results.csv", spooled))
        write_json(out_dir / "metrics.json", metrics)
        if spooled is not None:
            out = mapped_recording(out_dir / "results.npz", source=None, title=rec.title)
    if spooled is not None:
        spooled.spool.discard()
    write_json(out_dir / "run.json", run_info)
    return out
