"""One run end to end: scenario → system structure → FMUs → execution → results."""

from __future__ import annotations

import contextlib
import platform
import shutil
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from niswarm.models import PlantKind, diagonal_blocks, plant_spec

from ._fmus import ScenarioFmus, build_estimator_fmu, build_scenario_fmus
from .master._algorithm import AlgorithmKind, algorithm_for
from .master._downlink import CommandDownlink
from .master._estimator import CommandKalmanFilter
from .master._execution import Execution, LoopPath, Manipulator, Observer, RunStatus, StatusKind
from .master._failures import AgentFailures
from .master._interrupt import terminate_as_interrupt
from .master._links import Channel, LinkNetwork
from .master._manipulators import FixHold, PositionDelay, PositionNoise, PositionOutliers
from .master._observers import Progress, Recorder
from .master._onboard import OnboardEstimator
from .master._radio import BernoulliLoss, GilbertElliottLoss, LossProcess, RadioLink
from .master._streams import RandomStream, link_generator, stream_generator
from .master._structure import SystemStructure
from .master._wind import DrydenTurbulence, WindField
from .results._failure_metrics import failure_metrics, failure_recording
from .results._metrics import CommandLimits, compute_metrics
from .results._publish import StagedRun
from .results._recording import Recording
from .results._writer import write_csv, write_json, write_npz
from .scenario._format import (
    CommunicationMode,
    Downlink,
    EstimatorKind,
    LinkRadio,
    LossModel,
    Plant,
    Radio,
    Scenario,
    Turbulence,
)
from .scenario._load import LoadedScenario, load_scenario
from .scenario._problems import Problem, ProblemKind, ScenarioError
from .scenario._theory import stability_problems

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


def run_scenario(scenario: LoadedScenario | Scenario | str | Path, *,
                 out_dir: Path | str | None = None, plant: PlantKind | None = None,
                 algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL, progress: bool = False,
                 observers: Sequence[Observer] = (), allow_unstable: bool = False,
                 fmus: ScenarioFmus | None = None, loop: LoopPath | None = None,
                 cache: bool = True, threads: int = 1) -> RunResult:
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
            bit-identical to one thread; ``run.json`` records ``threads`` and why).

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
    check0 = time.perf_counter()
    # The certificate depends on the plant (a quadcopter's inner loop): check the scenario
    # as it will run, after the ``plant`` override.
    loaded = _loaded(scenario, allow_unstable or plant is not None)
    sc = _with_imu_seeds(with_plant(loaded.scenario, plant) if plant else loaded.scenario)
    loaded = LoadedScenario(sc, loaded.source, loaded.text)
    if not allow_unstable:
        _refuse_unstable(loaded)
    check = time.perf_counter() - check0
    out = Path(out_dir) if out_dir is not None else None
    with contextlib.ExitStack() as stack:
        stack.enter_context(terminate_as_interrupt())  # SIGTERM like Ctrl-C, temp folders removed
        scratch = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="niswarm-run-")))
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
            controller_fmu=fmus.controller.path if fmus.controller else None)
        recorder = Recorder(every=sc.outputs.record_every)
        all_observers = [recorder, *observers] + ([Progress()] if progress else [])
        workdir = scratch / "work"
        workdir.mkdir()
        radio, downlink = _radio_link(sc), _downlink(sc, structure.m)
        onboard = _onboard_estimator(sc, structure, fmus, scratch / "estimator")
        links = _link_network(sc, structure)
        failures = AgentFailures(structure, sc.failures) if sc.failures else None
        execution = Execution(structure, workdir=workdir, algorithm=algorithm_for(algorithm),
                              observers=all_observers,
                              manipulators=_manipulators(sc, radio, onboard),
                              wind=_wind_field(sc, structure.m), loop=loop, threads=threads,
                              links=links, failures=failures, downlink=downlink)
        wall0 = time.perf_counter()
        status = execution.run()
        wall = time.perf_counter() - wall0
        simulated = status.steps_completed * structure.step
        loop_wall = execution.loop_wall_time_s  # the one real-time factor: loop only
        rtf = simulated / loop_wall if loop_wall > 0 else float("inf")
        recording = recorder.recording()
        if recording is not None and failures is not None:
            recording = failure_recording(recording, structure.eta, [
                (structure.time(k), eta) for k, eta in failures.eta_changes], failures.failed_at())
        metrics = None
        if recording is not None and recording.t.size:
            events = [structure.time(k) for k in structure.event_steps]
            metrics = compute_metrics(recording, events=events,
                                      limits=_command_limits(sc, structure.agent_names),
                                      failed_at=failures.failed_at() if failures else None) | {
                "complete": status.kind is StatusKind.COMPLETED}
            if radio is not None:
                _add_radio(metrics, radio.statistics().summary(structure.agent_names))
            if downlink is not None:
                _add_downlink(metrics, downlink.statistics().summary(structure.agent_names))
            if links is not None:
                _add_links(metrics, links.statistics().summary(structure.agent_names))
            if onboard is not None:
                metrics["estimator"] = onboard.statistics.summary()
            if failures is not None:
                metrics["failures"] = failure_metrics(recording, failures.summary())
        hashes = execution.fmu_hashes()
        if stage is not None and out is not None:  # built FMUs are published into out/fmus
            hashes = {_moved(p, stage.path, stage.out): h for p, h in hashes.items()}
        run_info = {
            "status": str(status), "scenario": sc.model_dump(mode="json"),
            "scenario_file": str(loaded.source), "seed": sc.seed,
            "algorithm": algorithm.value, "communication_mode": sc.communication.mode.value,
            "batched_fmi_calls": execution.batched,
            "loop_path": execution.loop_path.value,
            "loop_path_reason": execution.loop_path_reason,
            "threads": execution.threads, "threads_reason": execution.threads_reason,
            "versions": _versions(), "fmus": hashes,
            "wall_time_s": wall, "loop_wall_time_s": loop_wall, "simulated_time_s": simulated,
            "real_time_factor": rtf,
            "steps_completed": status.steps_completed, "n_steps": structure.n_steps,
            "loop": _loop(structure)}
        if failures is not None:
            run_info["failures"] = failures.summary()
        write0 = time.perf_counter()
        if stage is not None:
            _write(stage.path, sc, recording, metrics, run_info)
            stage.publish()
        stages = {"check": check, "build": build, "simulate": wall, "write": time.perf_counter() - write0}
    return RunResult(status, out, recording, metrics, run_info, wall, rtf, stages)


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
    """Per agent (in ``order``), the inner-loop limits of a built-in quadcopter plant (its
    defaults with the scenario's overrides); None for other plants."""
    by_name = {a.name: a for a in sc.agents}
    out: list[CommandLimits | None] = []
    for name in order:
        plant = by_name[name].plant or sc.plant
        if plant.fmu is not None or plant.model is not PlantKind.QUADCOPTER:
            out.append(None)
            continue
        p = plant_spec(plant.model).parameter_defaults | plant.parameters
        out.append(CommandLimits(a_z_min=p["collective_thrust_min"] / p["mass"],
                                 a_z_max=p["collective_thrust_max"] / p["mass"],
                                 gravity=p["gravity"], tilt_max=p["tilt_max"]))
    return out


def _add_radio(metrics: dict[str, Any], radio: dict[str, Any]) -> None:
    """The radio's counts in ``metrics``: ``radio`` itself, and ``packets_lost`` per group
    and per agent beside the other figures."""
    metrics["radio"] = radio
    for name, link in radio["agents"].items():
        metrics["agents"][name]["packets_lost"] = link["lost"]
    for group in metrics["groups"].values():
        group["packets_lost"] = sum(radio["agents"][a]["lost"] for a in group["agents"])


def _add_downlink(metrics: dict[str, Any], downlink: dict[str, Any]) -> None:
    """The command link's counts in ``metrics``: ``downlink`` (as ``radio``), and
    ``commands_lost`` per group and per agent."""
    metrics["downlink"] = downlink
    for name, link in downlink["agents"].items():
        metrics["agents"][name]["commands_lost"] = link["lost"]
    for group in metrics["groups"].values():
        group["commands_lost"] = sum(downlink["agents"][a]["lost"] for a in group["agents"])


def _add_links(metrics: dict[str, Any], links: dict[str, Any]) -> None:
    """Decentralised mode: the links' counts as ``links``, and ``packets_lost`` per agent
    (the messages it missed) and per group beside the other figures."""
    metrics["links"] = links
    for name, incoming in links["agents"].items():
        metrics["agents"][name]["packets_lost"] = incoming["lost"]
    for group in metrics["groups"].values():
        group["packets_lost"] = sum(links["agents"][a]["lost"] for a in group["agents"])


def _loss_process(radio: Radio | LinkRadio | Downlink) -> LossProcess | None:
    if radio.loss is LossModel.BERNOULLI:
        return BernoulliLoss(p=radio.loss_probability)
    if radio.loss is LossModel.GILBERT_ELLIOTT:
        return GilbertElliottLoss(p_good_to_bad=radio.p_good_to_bad,
                                  p_bad_to_good=radio.p_bad_to_good,
                                  loss_good=radio.loss_good, loss_bad=radio.loss_bad)
    return None


def _radio_link(scenario: Scenario) -> RadioLink | None:
    """The scenario's radio, or None when every report arrives at every step (then the
    run is exactly the run without a radio)."""
    radio = scenario.radio
    if radio.loss is LossModel.NONE and radio.uplink_every == 1:
        return None
    return RadioLink(loss=_loss_process(radio), every=radio.uplink_every,
                     rng=stream_generator(scenario.seed, RandomStream.RADIO))


def _downlink(scenario: Scenario, m: int) -> CommandDownlink | None:
    """The scenario's command link for m agents, or None when every command arrives at
    once (then the run is exactly the run without one)."""
    link = scenario.radio.downlink
    if link.loss is LossModel.NONE and link.delay_steps == 0:
        return None
    return CommandDownlink(agents=m, loss=_loss_process(link), delay_steps=link.delay_steps,
                           rng=stream_generator(scenario.seed, RandomStream.DOWNLINK))
def _link_network(scenario: Scenario, structure: SystemStructure) -> LinkNetwork | None:
    """Decentralised mode: a channel per directed link j -> i of L_f, with the settings in
    force on it and its own random stream; None in base-station mode."""
    comm = scenario.communication
    if comm.mode is not CommunicationMode.DECENTRALISED:
        return None
    names = structure.agent_names
    index = {name: i for i, name in enumerate(names)}
    overrides = {(index[o.source], index[o.sink]): o for o in comm.links}
    L = structure.L_f
    rows = np.repeat(np.arange(structure.m), np.diff(L.indptr))
    channels = {}
    for i, j in zip(rows.tolist(), L.indices.tolist()):
        if i == j:
            continue
        settings = comm.settings(overrides.get((j, i)))
        channels[(j, i)] = Channel(loss=_loss_process(settings), latency=settings.latency_steps,
                                   every=settings.broadcast_every,
                                   rng=link_generator(scenario.seed, names[j], names[i]))
    return LinkNetwork(L_f=L, channels=channels, names=names)


def _with_imu_seeds(sc: Scenario) -> Scenario:
    """With the on-board estimator, every built-in quadcopter gets the seed of its IMU
    noise (``imu_seed``) from the scenario's IMU stream, one per agent in file order."""
    if sc.estimator.kind is not EstimatorKind.IMU_KALMAN:
        return sc
    seeds = stream_generator(sc.seed, RandomStream.IMU).integers(0, 2**53, size=len(sc.agents))
    agents = []
    for agent, seed in zip(sc.agents, seeds):
        plant = agent.plant or sc.plant
        if plant.fmu is None and plant.model is PlantKind.QUADCOPTER:
            plant = plant.model_copy(update={"parameters": {**plant.parameters,
                                                            "imu_seed": float(seed)}})
            agent = agent.model_copy(update={"plant": plant})
        agents.append(agent)
    return sc.model_copy(update={"agents": tuple(agents)})


def _onboard_estimator(sc: Scenario, structure: SystemStructure, fmus: ScenarioFmus,
                       workdir: Path) -> OnboardEstimator | None:
    """One estimator FMU instance per agent (``estimator.kind = "imu-kalman"``), started at
    the agent's initial position at rest; None without one."""
    est = sc.estimator
    if est.kind is not EstimatorKind.IMU_KALMAN or fmus.estimator is None:
        return None
    by_name = {a.name: a for a in sc.agents}
    fix_std = est.fix_std or sc.measurement.position_noise_std
    parameters = []
    for name in structure.agent_names:
        agent = by_name[name]
        plant = agent.plant or sc.plant
        gravity = plant.parameters.get("gravity", plant_spec(plant.model).parameter_defaults.get(
            "gravity", 9.81)) if plant.fmu is None else 9.81
        parameters.append({"acceleration_psd": est.acceleration_psd, "bias_psd": est.bias_psd,
                           "fix_std": fix_std, "gate": est.gate, "gravity": gravity,
                           "init_pos_std": fix_std,
                           **{f"init_pos.{c}": v for c, v in zip("xyz", agent.position)}})
    workdir.mkdir(parents=True, exist_ok=True)
    return OnboardEstimator(fmu=fmus.estimator.path, workdir=workdir, names=structure.agent_names,
                            parameters=parameters, step=structure.step,
                            t_end=structure.time(structure.n_steps),
                            fix_every=sc.measurement.fix_every)


def _manipulators(scenario: Scenario, radio: RadioLink | None,
                  onboard: OnboardEstimator | None = None) -> list[Manipulator]:
    """The scenario's measurement chain: sensor noise, outliers, the agent's estimator (or
    the last fix held between fixes), then the radio (loss, report rate), then the link
    latency; randomness only from Generators derived from the scenario's ``seed``, one
    stream per source."""
    m = scenario.measurement
    out: list[Manipulator] = []
    if m.position_noise_std > 0.0:
        out.append(PositionNoise(std=m.position_noise_std,
                                 rng=stream_generator(scenario.seed, RandomStream.POSITION_NOISE)))
    if m.outlier_probability > 0.0:
        out.append(PositionOutliers(probability=m.outlier_probability,
                                    distance=m.outlier_distance, every=m.fix_every,
                                    rng=stream_generator(scenario.seed, RandomStream.OUTLIERS)))
    est = scenario.estimator
    if onboard is not None:
        out.append(onboard)
    elif m.fix_every > 1:
        out.append(FixHold(every=m.fix_every))
    if est.kind is EstimatorKind.COMMAND_KALMAN:
        out.append(CommandKalmanFilter(step=scenario.simulation.communication_step,
                                       acceleration_psd=est.acceleration_psd,
                                       fix_std=est.fix_std or m.position_noise_std))
    if radio is not None:
        out.append(radio)
    if m.delay_steps > 0:
        out.append(PositionDelay(steps=m.delay_steps))
    return out


def _wind_field(scenario: Scenario, m: int) -> WindField | None:
    """The scenario's wind at the m agents, or None in still air (then the plants' wind
    inputs are never written: the run is exactly the run without wind)."""
    wind = scenario.wind
    if wind.turbulence is Turbulence.NONE and not any(wind.mean):
        return None
    gusts = None
    if wind.turbulence is Turbulence.DRYDEN:
        gusts = DrydenTurbulence(sigma=wind.sigma, length_scale=wind.length_scale, mean=wind.mean,
                                 step=scenario.simulation.communication_step, m=m,
                                 rng=stream_generator(scenario.seed, RandomStream.WIND))
    return WindField(mean=wind.mean, turbulence=gusts, m=m)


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
    """Write this run's result files into its (fresh, staging) folder, run.json last."""
    if rec is not None and rec.t.size and metrics is not None:
        write_npz(out_dir / "results.npz", rec)
        if sc.outputs.csv:
            write_csv(out_dir / "results.csv", rec)
        write_json(out_dir / "metrics.json", metrics)
    write_json(out_dir / "run.json", run_info)
