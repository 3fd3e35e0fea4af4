"""Co-simulation scaling benchmark: niswarm's master for N = 4 ... 16,384 quadcopter agents.

Run ``python benchmarks/cosim_scaling.py`` (full sizes, tens of minutes on 2 cores),
``--quick`` (0.1 s simulated, N <= 64) or ``--sizes 4 16 --duration 1.0``.

**Primary figures: instruction and cache-miss counts** (``_instruction_counts.py``, under
callgrind, N = 64 ... 16,384, ``--count-sizes``): per agent-step of the bare doStep loop,
repeatable on a loaded machine.  Wall and CPU times below are secondary on a shared machine.

The system (one per N, generated in memory and validated like a scenario file):
one group of N agents on an undirected ring (weights 1), one static target pinned to
agent 1 (gain 1), a circle formation of radius N*0.3/(2*pi) m (0.3 m between
neighbours), quadcopter plant FMUs and the NI controller FMU (the defaults of
``scenarios/exp1.toml``: sigma = 20, N(s) = -(s+1)/(s+10)), communication step 0.01 s,
RK4 integration step 0.001 s inside every FMU (10 sub-steps per communication step).
Agents start on their formation slots plus seeded N(0, 0.05 m) noise in x and y.

What is measured, in this process unless said otherwise:

* ``setup``: instantiating and initialising the 2N FMU instances (not in the loop time).
* ``loop``: niswarm's :class:`Execution` stepping loop (n_steps+1 exchanges with the
  sparse graph sum xi = L_f (y - h) + L_tau r, n_steps advances, the time-series
  recorder an ordinary run uses), from the first communication point to the last.
  ``wall/sim`` = loop / simulated time; ``agent-steps/s`` = N * n_steps / loop;
  ``RTF`` (real-time factor) = simulated time / loop.
* ``raw``: the baseline: a second set of instances of the same two FMUs (same N, same
  parameters, inputs set once by one exchange) stepped ``n_steps`` times calling only
  ``fmi2DoStep`` of every controller and plant, through the adapter's C batch loop (one
  ctypes call per communication point, so no Python cost per instance).  ``master/raw`` =
  loop / raw is the master's whole cost relative
  to the FMU calls it cannot avoid (1.0 would be a free master); ``us/doStep`` =
  raw / (2 N n_steps).
* libcosim (libcosimpy 0.0.6, in a subprocess because it can segfault): the same two
  FMUs, N plants and N controllers, 6 N real connections (plant pos -> controller xi,
  controller u -> plant a_cmd), the same steps.  libcosim connects variables one to one,
  so the graph sum cannot be expressed without an extra FMU: **each controller's xi is
  wired from its own plant's pos; the graph sum, formation and target are omitted**
  (less work than niswarm does, so the comparison favours libcosim).  No libcosim
  observer is attached (niswarm's loop includes its recorder: again in libcosim's
  favour).  libcosim steps slaves on worker threads; by default the child is pinned to
  one CPU (``--libcosim-all-cpus`` lifts that) and both its wall and its CPU time are
  reported.  ``lc/ns`` = libcosim simulate_until wall (or CPU) time / niswarm loop time
  on the full ring system; ``lc/twin`` = the same against niswarm (Jacobi algorithm, as
  libcosim) running libcosim's system (:func:`own_position_scenario`: N one-agent
  groups pinned to a target at the origin, so xi_i = y_i): the like-for-like ratio of
  cost (niswarm's Jacobi also delays xi by one step, as an exported base-station FMU does,
  where libcosim's direct wires do not: values differ, the work per step is the same).
  Above 1 means niswarm is faster.

Loop and bare-loop times are taken both as wall time (``perf_counter``) and as process CPU
time (``process_time``; niswarm's loop is single-threaded, so its CPU time is what one
undisturbed core would need): the ``(CPU)`` columns.  Every measurement is the minimum
over ``--repeats`` runs (the machine is shared and noisy; the minimum is the least
disturbed figure).

**Threads on a shared machine** (the last three rows of the goal table): the loop's threads
meet at a barrier every point, so one thread kept off its CPU stalls the other, and the wall
ratio ``threads / 1 thread`` measures the other jobs as much as niswarm.  Each loop run
therefore also reads every thread's on-CPU time and run-queue delay
(``/proc/self/task/*/schedstat``) and the machine's busy time (``/proc/stat``):
``on-CPU (busiest thread)`` = the one thread's on-CPU time / the busiest thread's of the
threads' run (what the wall ratio would be with nothing else running, barrier wake-ups
aside), ``run-queue delay / wall`` = the threads' mean time runnable without a free CPU
over the loop's wall time, ``others' CPU`` = the cores the rest of the machine used during
the threads' loop (at 1.0 two threads share one core: the wall ratio cannot exceed 1).
Minima over the repeats, like the times; ``/proc/stat`` counts in scheduler ticks (10 ms), so
``others' CPU`` means something for loops of a second, not of milliseconds.  All timings are ratios against
baselines measured in the same invocation, on the same machine, at the same moment.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from niswarm.fmus import BuiltFmu, fmi_header_dir
from niswarm.orchestrator import (
    AlgorithmKind,
    BlockEvent,
    Execution,
    LoadedScenario,
    LoopPath,
    PlantKind,
    Recorder,
    RunStatus,
    Scenario,
    ScenarioError,
    ScenarioFmus,
    StartEvent,
    StatusKind,
    StepEvent,
    SystemStructure,
    algorithm_for,
    build_scenario_fmus,
    loads_scenario,
)
from niswarm.orchestrator.master.native import BatchLibrary, StepBatch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _instruction_counts import CountFigures, callgrind_available, count_size, format_count_table  # noqa: E402 - the benchmarks folder is no package

__all__ = ["SizeFigures", "LibcosimFigures", "scaling_scenario", "build_benchmark_fmus",
           "own_position_scenario", "measure_size", "format_table", "format_libcosim_table",
           "main"]

FULL_SIZES = (4, 16, 64, 256, 1024, 2048, 4096, 16384)
QUICK_SIZES = (4, 16, 64)
COUNT_SIZES = (64, 256, 1024, 4096, 16384)  # the callgrind counts
QUICK_COUNT_SIZES = (64, 256)
QUICK_DURATION = 0.1
COMM_STEP = 0.01
INTEGRATION_STEP = 0.001
SPACING = 0.3  # m between neighbours on the formation circle
NOISE = 0.05  # m, standard deviation of the initial xy offset from the formation slot
TARGET = (0.0, 0.0, 1.0)
LIBCOSIM_TIMEOUT_S = 600.0


def default_duration(n: int) -> float:
    """Simulated time [s] for N agents in a full run (keeps the run to a few minutes)."""
    return (2.0 if n <= 64 else 1.0 if n <= 256 else 0.5 if n <= 1024 else 0.25 if n <= 4096
            else 0.1)


# --------------------------------------------------------------------------- the system
def _ring_agents(n: int, rng: np.random.Generator) -> tuple[list[str], list[float], float, list[dict]]:
    """Names, formation phases [rad], radius [m] and agent records (slot + xy noise)."""
    if n < 3:
        raise ValueError(f"'n' must be >= 3 for a ring (got {n})")
    names = [f"cf{i + 1}" for i in range(n)]
    phases = [2.0 * math.pi * i / n for i in range(n)]
    radius = n * SPACING / (2.0 * math.pi)
    noise = rng.normal(0.0, NOISE, size=(n, 2))
    agents = [{"name": name, "position": (TARGET[0] + radius * math.cos(p) + dx,
                                          TARGET[1] + radius * math.sin(p) + dy, TARGET[2])}
              for name, p, (dx, dy) in zip(names, phases, noise)]
    return names, phases, radius, agents


FULL_CHECK_MAX_N = 512  # above: the schema only (run_scenario certifies it once)


def _validated(data: dict) -> Scenario:
    """The scenario, validated like a scenario file up to FULL_CHECK_MAX_N agents; above,
    by the schema only: the theory checks (Assumptions 1-3 and the certificate, a mode per
    eigenvalue of the one group's L_ii: linear in N, ≈ 0.4 ms per agent, and the
    eigenvalues banded above 2048 agents, docs/theory.md) are skipped here;
    ``run_scenario`` certifies a bare Scenario record anyway, so they run once, not twice.
    The ring's Laplacian spectrum lies in (0, 5] at every N, so the certificate passed at
    small N holds; the run's completion checks the rest."""
    try:
        if len(data["agents"]) > FULL_CHECK_MAX_N:
            return Scenario.model_validate(data)
        return loads_scenario(data, file="<benchmark>").scenario
    except (ScenarioError, ValueError) as exc:
        raise ValueError(f"benchmark scenario is invalid: {exc}") from exc


def _common(name: str, description: str, duration: float, agents: list[dict]) -> dict:
    return {
        "name": name, "description": description,
        "simulation": {"duration": duration, "communication_step": COMM_STEP,
                       "integration_step": INTEGRATION_STEP},
        "controller": {"sigma": 20.0,
                       "transfer_function": {"num": [-1.0, -1.0], "den": [1.0, 10.0]}},
        "plant": {"model": "quadcopter"},
        "agents": agents,
        "outputs": {"csv": False},
    }


def scaling_scenario(n: int, *, duration: float, rng: np.random.Generator) -> Scenario:
    """The benchmark scenario for ``n`` agents (validated like a scenario file).

    Raises ValueError listing every problem if the generated scenario is invalid.
    """
    names, phases, radius, agents = _ring_agents(n, rng)
    return _validated(_common(f"scaling-{n}", f"cosim_scaling: {n} quadcopters on a ring",
                              duration, agents) | {
        "groups": [{"name": "A", "agents": names,
                    "formation": {"kind": "circle", "radius": radius, "angular_rate": 0.02,
                                  "phases": phases}}],
        "targets": [{"name": "T1", "trajectory": {"kind": "static", "position": TARGET}}],
        "graph": {"edges": [{"between": [names[i], names[(i + 1) % n]], "weight": 1.0}
                            for i in range(n)],
                  "pins": [{"target": "T1", "agent": names[0], "gain": 1.0}]},
    })


def own_position_scenario(n: int, *, duration: float, rng: np.random.Generator) -> Scenario:
    """libcosim's comparison system as a niswarm scenario: xi_i = y_i exactly.

    Each agent is its own group (zero formation offset) pinned with gain 1 to a static
    target at the origin, so L_f = I, r = 0 and xi = L_f (y - h) + L_tau r = y: every
    controller sees only its own plant's position, as in the libcosim wiring.  Same
    agents and initial positions as :func:`scaling_scenario` for the same ``rng`` state.
    """
    names, _, _, agents = _ring_agents(n, rng)
    return _validated(_common(f"own-position-{n}", f"cosim_scaling: {n} decoupled loops",
                              duration, agents) | {
        "groups": [{"name": f"G{name}", "agents": [name],
                    "formation": {"kind": "constant", "offsets": [(0.0, 0.0, 0.0)]}}
                   for name in names],
        "targets": [{"name": "T0", "trajectory": {"kind": "static", "position": (0.0, 0.0, 0.0)}}],
        "graph": {"pins": [{"target": "T0", "agent": name, "gain": 1.0} for name in names]},
    })


# --------------------------------------------------------------------------- records
@dataclass(frozen=True, slots=True)
class LibcosimFigures:
    """One libcosim run in a child process; ``error`` is set (and times NaN) on failure."""

    setup_s: float
    wall_s: float
    cpu_s: float
    error: str = ""
    final_positions: tuple[tuple[float, float, float], ...] = ()  # [m], only when probed


@dataclass(frozen=True, slots=True)
class SizeFigures:
    """The figures of one N. Times [s] are minima over the repeats."""

    n: int
    simulated_s: float
    n_steps: int
    setup_s: float
    loop_s: float
    loop_cpu_s: float
    raw_s: float
    raw_cpu_s: float
    libcosim: LibcosimFigures | None
    twin_loop_s: float = math.nan  # niswarm on libcosim's own-position system
    twin_loop_cpu_s: float = math.nan
    # "before": the Python reference path (every run's loop before the C loop existed)
    py_loop_s: float = math.nan
    py_loop_cpu_s: float = math.nan
    py_twin_loop_s: float = math.nan
    py_twin_loop_cpu_s: float = math.nan
    # the C loop on ``threads`` threads (wall: CPU time sums over threads)
    threads: int = 1
    thr_loop_s: float = math.nan
    # building the scenario (validated: FULL_CHECK_MAX_N) and its SystemStructure, once
    build_s: float = math.nan
    # scheduling (Scheduling, /proc schedstat): the one thread's on-CPU time in the loop,
    # the busiest of the ``threads`` threads', their mean run-queue delay, and the CPU the
    # rest of the machine used during the threads' loop [cores]
    loop_busiest_s: float = math.nan
    thr_busiest_s: float = math.nan
    thr_wait_s: float = math.nan
    thr_others_cores: float = math.nan

    @property
    def wall_per_sim(self) -> float:
        return self.loop_s / self.simulated_s

    @property
    def agent_steps_per_s(self) -> float:
        return self.n * self.n_steps / self.loop_s

    @property
    def real_time_factor(self) -> float:
        return self.simulated_s / self.loop_s

    @property
    def real_time_factor_cpu(self) -> float:
        return self.simulated_s / self.loop_cpu_s

    @property
    def master_over_raw(self) -> float:
        return self.loop_s / self.raw_s

    @property
    def master_over_raw_cpu(self) -> float:
        return self.loop_cpu_s / self.raw_cpu_s

    @property
    def master_over_raw_cpu_before(self) -> float:
        return self.py_loop_cpu_s / self.raw_cpu_s

    @property
    def real_time_factor_threads(self) -> float:
        return self.simulated_s / self.thr_loop_s

    @property
    def us_per_dostep(self) -> float:
        return 1e6 * self.raw_s / (2 * self.n * self.n_steps)


# --------------------------------------------------------------------------- niswarm
_TASKS = Path("/proc/self/task")
_STAT = Path("/proc/stat")


def thread_times(tasks: Path = _TASKS) -> dict[int, tuple[float, float]]:
    """Per thread of this process: (seconds on a CPU, seconds runnable but waiting for
    one: the run-queue delay) from ``/proc/self/task/*/schedstat`` (empty without it).  The
    calling thread's on-CPU time is its ``time.thread_time()`` (schedstat updates a running
    thread's only at a scheduler tick; a sleeping thread's is exact)."""
    own = threading.get_native_id() if tasks == _TASKS else None
    out: dict[int, tuple[float, float]] = {}
    try:
        entries = list(tasks.iterdir())
    except OSError:
        return out
    for task in entries:
        try:
            on_cpu, waiting = (int(x) for x in (task / "schedstat").read_text().split()[:2])
        except (OSError, ValueError):
            continue
        tid = int(task.name)
        out[tid] = (time.thread_time() if tid == own else on_cpu / 1e9, waiting / 1e9)
    return out


def machine_busy_s(stat: Path = _STAT) -> float:
    """CPU-seconds every CPU of the machine has been busy since boot (``/proc/stat``: all
    but idle and iowait), NaN without it."""
    try:
        fields = [int(x) for x in stat.read_text().split("\n", 1)[0].split()[1:9]]
    except (OSError, ValueError):
        return math.nan
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True, slots=True)
class Scheduling:
    """How the loop's threads were scheduled: ``busiest_s`` the largest on-CPU time of one
    thread (with the threads' work split evenly and nothing else running, the loop's wall
    time would be about this), ``wait_s`` the threads' mean run-queue delay (runnable,
    no CPU free), ``others_cores`` the CPU the rest of the machine used meanwhile [cores]."""

    busiest_s: float
    wait_s: float
    others_cores: float


def scheduling(before: dict[int, tuple[float, float]], after: dict[int, tuple[float, float]],
               busy_s: float, own_cpu_s: float, wall_s: float) -> Scheduling:
    """The :class:`Scheduling` between two :func:`thread_times` snapshots (threads that ran
    at least 1 % of ``wall_s``: the stepping threads), ``busy_s`` machine CPU-seconds and
    ``own_cpu_s`` this process's between them."""
    deltas = [(a[0] - before.get(t, (0.0, 0.0))[0], a[1] - before.get(t, (0.0, 0.0))[1])
              for t, a in after.items()]
    ran = [d for d in deltas if d[0] >= 0.01 * wall_s]
    if not ran:
        return Scheduling(math.nan, math.nan, (busy_s - own_cpu_s) / wall_s)
    return Scheduling(max(d[0] for d in ran), sum(d[1] for d in ran) / len(ran),
                      (busy_s - own_cpu_s) / wall_s)


class _LoopClock:
    """Observer timing the stepping loop (wall, process CPU, each thread's on-CPU time and
    run-queue delay, the machine's busy time): first point to the last."""

    def __init__(self) -> None:
        self.start = self.end = self.cpu_start = self.cpu_end = math.nan
        self.threads0: dict[int, tuple[float, float]] = {}
        self.threads1: dict[int, tuple[float, float]] = {}
        self.busy0 = self.busy1 = math.nan

    def on_start(self, event: StartEvent) -> None:
        self.n_steps = event.structure.n_steps
        self.threads0, self.busy0 = thread_times(), machine_busy_s()
        self.start, self.cpu_start = time.perf_counter(), time.process_time()

    def _stop(self) -> None:
        self.end, self.cpu_end = time.perf_counter(), time.process_time()
        self.threads1, self.busy1 = thread_times(), machine_busy_s()

    def on_step(self, event: StepEvent) -> None:
        if event.k == self.n_steps:
            self._stop()

    def on_block(self, event: BlockEvent) -> None:  # lets the C loop run many points per call
        if event.k0 + event.count - 1 == self.n_steps:
            self._stop()

    def scheduling(self) -> Scheduling:
        return scheduling(self.threads0, self.threads1, self.busy1 - self.busy0,
                          self.cpu_end - self.cpu_start, self.end - self.start)

    def on_end(self, status: RunStatus) -> None:
        pass


def _time_run(structure: SystemStructure, workdir: Path, *,
              algorithm: AlgorithmKind = AlgorithmKind.SEQUENTIAL,
              loop: LoopPath | None = None, threads: int = 1) -> tuple[float, ...]:
    """(setup, loop wall, loop CPU, busiest thread's on-CPU, mean run-queue delay) seconds
    and the others' CPU [cores] (:class:`Scheduling`) of one full niswarm execution on
    ``loop`` (None: the fastest, the C block loop; ``LoopPath.PYTHON``: the reference path,
    what every run used before the C loop) with ``threads``."""
    clock = _LoopClock()
    wall0 = time.perf_counter()
    ex = Execution(structure, workdir=workdir, algorithm=algorithm_for(algorithm),
                   observers=[Recorder(every=1), clock], loop=loop, threads=threads)
    status = ex.run()
    if status.kind is not StatusKind.COMPLETED:
        raise RuntimeError(f"niswarm run of {structure.m} agents did not complete: {status}")
    want = loop or LoopPath.C_BLOCK
    if ex.loop_path is not want or ex.threads != min(threads, structure.m):
        raise RuntimeError(f"ran {ex.loop_path} on {ex.threads} thread(s), not {want} on {threads}")
    sched = clock.scheduling()
    return (clock.start - wall0, clock.end - clock.start, clock.cpu_end - clock.cpu_start,
            sched.busiest_s, sched.wait_s, sched.others_cores)


def _time_raw(structure: SystemStructure, workdir: Path) -> tuple[float, float]:
    """(wall, CPU) seconds of the bare fmi2DoStep calls over fresh instances: the adapter's
    C batch loop (one ctypes call per communication point; no Python per instance)."""
    ex = Execution(structure, workdir=workdir)
    ex.instantiate()
    try:
        ex.algorithm.exchange(ex, 0)  # inputs as in the run's first point, then held
        step_all = StepBatch(BatchLibrary.load(), ex.slaves)
        h = structure.step
        start, cpu = time.perf_counter(), time.process_time()
        for k in range(structure.n_steps):
            step_all(structure.time(k), h)
        raw, cpu = time.perf_counter() - start, time.process_time() - cpu
    finally:
        ex.free()
    return raw, cpu


# --------------------------------------------------------------------------- libcosim
def _libcosim_spec(structure: SystemStructure) -> dict:
    agent0 = structure.agents[0]
    return {"plant": str(agent0.plant.path), "controller": str(agent0.controller.path),
            "plant_parameters": [dict(a.plant.parameters) for a in structure.agents],
            "controller_parameters": dict(agent0.controller.parameters),
            "step_ns": round(structure.step * 1e9), "n_steps": structure.n_steps}


def _libcosim_child(spec: dict) -> dict:
    """Build and run the libcosim system of ``spec``; return its timings (child process)."""
    from fmpy import read_model_description
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.ERROR)
    vr = {role: {v.name: v.valueReference for v in read_model_description(spec[role]).modelVariables}
          for role in ("plant", "controller")}
    t0 = time.perf_counter()
    ex = CosimExecution.from_step_size(spec["step_ns"])
    keep, plants = [], []
    for i, params in enumerate(spec["plant_parameters"]):
        plant_slave = CosimLocalSlave(fmu_path=spec["plant"], instance_name=f"cf{i + 1}.plant")
        ctrl_slave = CosimLocalSlave(fmu_path=spec["controller"], instance_name=f"cf{i + 1}.controller")
        keep += [plant_slave, ctrl_slave]
        p, c = ex.add_local_slave(plant_slave), ex.add_local_slave(ctrl_slave)
        plants.append(p)
        if p < 0 or c < 0:
            raise RuntimeError(f"libcosim could not add the slaves of agent {i + 1}")
        ok = [ex.real_initial_value(p, vr["plant"][k], v) for k, v in params.items()]
        ok += [ex.real_initial_value(c, vr["controller"][k], v)
               for k, v in spec["controller_parameters"].items()]
        for ax in "xyz":
            ok.append(ex.connect_real_variables(p, vr["plant"][f"pos.{ax}"], c,
                                                vr["controller"][f"xi.{ax}"]) == 0)
            ok.append(ex.connect_real_variables(c, vr["controller"][f"u.{ax}"], p,
                                                vr["plant"][f"a_cmd.{ax}"]) == 0)
        if not all(ok):
            raise RuntimeError(f"libcosim refused an initial value or connection of agent {i + 1}")
    probe = CosimObserver.create_last_value() if spec.get("probe") else None
    if probe is not None:  # tests only: reads every variable each step (slower)
        ex.add_observer(probe)
    setup = time.perf_counter() - t0
    end_ns = spec["n_steps"] * spec["step_ns"]
    wall0, cpu0 = time.perf_counter(), time.process_time()
    done = ex.simulate_until(end_ns)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    reached = ex.status().current_time
    if not done or reached != end_ns:
        raise RuntimeError(f"libcosim simulate_until failed (reached {reached} of {end_ns} ns)")
    out = {"setup_s": setup, "wall_s": wall, "cpu_s": cpu}
    if probe is not None:
        refs = [vr["plant"][f"pos.{ax}"] for ax in "xyz"]
        out["final_positions"] = [probe.last_real_values(p, refs) for p in plants]
    return out


def _run_libcosim(structure: SystemStructure, *, one_cpu: bool,
                  probe: bool = False) -> LibcosimFigures:
    """Run the libcosim comparison in a child process (it can segfault).

    ``probe`` (tests) adds a last-value observer and returns the final plant positions.
    """
    nan = math.nan
    env = dict(os.environ, NISWARM_BENCH_ONE_CPU="1" if one_cpu else "0")
    spec = _libcosim_spec(structure) | {"probe": probe}
    try:
        proc = subprocess.run([sys.executable, __file__, "--libcosim-child"],
                              input=json.dumps(spec), capture_output=True,
                              text=True, timeout=LIBCOSIM_TIMEOUT_S, env=env)
    except subprocess.TimeoutExpired:
        return LibcosimFigures(nan, nan, nan, f"timed out after {LIBCOSIM_TIMEOUT_S:g} s")
    if proc.returncode != 0:
        why = (f"killed by signal {-proc.returncode}" if proc.returncode < 0
               else f"exit {proc.returncode}")
        tail = proc.stderr.strip().splitlines()[-1:] or [""]
        return LibcosimFigures(nan, nan, nan, f"{why} {tail[0]}".strip())
    data = json.loads(proc.stdout.strip().splitlines()[-1])
    final = tuple(tuple(p) for p in data.pop("final_positions", ()))
    return LibcosimFigures(**data, final_positions=final)


def _child_main() -> int:
    if os.environ.get("NISWARM_BENCH_ONE_CPU") == "1" and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    print(json.dumps(_libcosim_child(json.loads(sys.stdin.read()))))
    return 0


def _best(a: LibcosimFigures | None, b: LibcosimFigures) -> LibcosimFigures:
    if a is None or a.error:
        return b
    return a if b.error or a.wall_s <= b.wall_s else b


# --------------------------------------------------------------------------- one size
def build_benchmark_fmus(out_dir: Path) -> ScenarioFmus:
    """The quadcopter and controller FMUs every size shares (they do not depend on N)."""
    scenario = scaling_scenario(4, duration=COMM_STEP, rng=np.random.default_rng(0))
    return build_scenario_fmus(scenario, out_dir)


def prebuilt_fmus(folder: Path) -> ScenarioFmus:
    """``quadcopter.fmu`` and ``sni_controller.fmu`` from ``folder`` (e.g. built by another
    version of niswarm, to compare FMU builds under the same master)."""
    def built(name: str) -> BuiltFmu:
        path = folder / f"{name}.fmu"
        if not path.is_file():
            raise SystemExit(f"--fmu-dir: {path} does not exist")
        return BuiltFmu(path=path, sha256="", model_name=name)

    return ScenarioFmus(controller=built("sni_controller"),
                        plants={PlantKind.QUADCOPTER: built("quadcopter")})


def measure_size(n: int, *, duration: float, fmus: ScenarioFmus, workdir: Path,
                 repeats: int = 1, libcosim: bool = True, libcosim_one_cpu: bool = True,
                 seed: int = 0, threads: int = 2, before: bool = True) -> SizeFigures:
    """All figures for ``n`` agents over ``duration`` simulated seconds.

    ``fmus`` from :func:`build_benchmark_fmus`; temporary files go under ``workdir``.
    Each time is the minimum over ``repeats`` runs (niswarm, bare loop, libcosim in turn).
    ``before`` also times the Python reference path; ``threads`` > 1 also times the C
    loop on that many threads.
    """
    build0 = time.perf_counter()
    structure = _structure(scaling_scenario(n, duration=duration, rng=np.random.default_rng(seed)),
                           fmus, workdir)
    build_s = time.perf_counter() - build0  # the scenario (validated) and its system structure
    twin = (_structure(own_position_scenario(n, duration=duration, rng=np.random.default_rng(seed)),
                       fmus, workdir) if libcosim else None)
    jacobi = AlgorithmKind.JACOBI  # the order libcosim exchanges values in
    runs: dict[str, object] = {
        "setup/loop/loop_cpu/loop_busiest": lambda d: _time_run(structure, d),
        "raw/raw_cpu": lambda d: _time_raw(structure, d)}
    if before:
        runs["-/py/py_cpu"] = lambda d: _time_run(structure, d, loop=LoopPath.PYTHON)
    if threads > 1:
        runs["-/thr/-/thr_busiest/thr_wait/thr_others"] = lambda d: _time_run(
            structure, d, threads=threads)
    if twin is not None:
        runs["-/twin/twin_cpu"] = lambda d: _time_run(twin, d, algorithm=jacobi)
        if before:
            runs["-/py_twin/py_twin_cpu"] = lambda d: _time_run(twin, d, algorithm=jacobi,
                                                                 loop=LoopPath.PYTHON)
    best: dict[str, float] = {}
    lc: LibcosimFigures | None = None
    for _ in range(repeats):
        for names, run in runs.items():
            with tempfile.TemporaryDirectory(prefix="niswarm-bench-", dir=workdir) as tmp:
                for name, t in zip(names.split("/"), run(Path(tmp))):
                    best[name] = min(best.get(name, math.inf), t)
        if twin is not None:
            lc = _best(lc, _run_libcosim(twin, one_cpu=libcosim_one_cpu))
    nan = math.nan
    return SizeFigures(n, structure.n_steps * structure.step, structure.n_steps,
                       best["setup"], best["loop"], best["loop_cpu"], best["raw"],
                       best["raw_cpu"], lc, best.get("twin", nan), best.get("twin_cpu", nan),
                       best.get("py", nan), best.get("py_cpu", nan), best.get("py_twin", nan),
                       best.get("py_twin_cpu", nan), threads, best.get("thr", nan), build_s,
                       best.get("loop_busiest", nan), best.get("thr_busiest", nan),
                       best.get("thr_wait", nan), best.get("thr_others", nan))


def _structure(scenario: Scenario, fmus: ScenarioFmus, workdir: Path) -> SystemStructure:
    loaded = LoadedScenario(scenario, workdir / f"{scenario.name}.toml", "")
    return SystemStructure.build(loaded, plant_fmus={k: b.path for k, b in fmus.plants.items()},
                                 controller_fmu=fmus.controller.path)


# --------------------------------------------------------------------------- output
_HEADER = ("N", "sim s", "steps", "setup s", "wall/sim", "agent-steps/s", "RTF", "(CPU)",
           "master/raw", "(CPU)", "us/doStep")
_LC_HEADER = ("N", "lc setup s", "lc wall s", "lc CPU s", "lc/ns wall", "lc/ns CPU",
              "lc/twin wall", "lc/twin CPU", "lc/raw CPU")


def _row(f: SizeFigures) -> tuple[str, ...]:
    return (str(f.n), f"{f.simulated_s:g}", str(f.n_steps), f"{f.setup_s:.2f}",
            f"{f.wall_per_sim:.3f}", f"{f.agent_steps_per_s:,.0f}", f"{f.real_time_factor:.2f}",
            f"{f.real_time_factor_cpu:.2f}", f"{f.master_over_raw:.2f}",
            f"{f.master_over_raw_cpu:.2f}", f"{f.us_per_dostep:.2f}")


def _lc_row(f: SizeFigures) -> tuple[str, ...]:
    lc = f.libcosim
    if lc is None or lc.error:
        return (str(f.n), *(["failed" if lc else "-"] * (len(_LC_HEADER) - 1)))
    return (str(f.n), f"{lc.setup_s:.2f}", f"{lc.wall_s:.3f}", f"{lc.cpu_s:.3f}",
            f"{lc.wall_s / f.loop_s:.2f}", f"{lc.cpu_s / f.loop_cpu_s:.2f}",
            f"{lc.wall_s / f.twin_loop_s:.2f}", f"{lc.cpu_s / f.twin_loop_cpu_s:.2f}",
            f"{lc.cpu_s / f.raw_cpu_s:.2f}")


def _grid(header: tuple[str, ...], body: list[tuple[str, ...]]) -> str:
    cells = [header, *body]
    widths = [max(len(c[i]) for c in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def format_table(rows: Sequence[SizeFigures]) -> str:
    """The niswarm table: one line per N."""
    return _grid(_HEADER, [_row(f) for f in rows])


def format_libcosim_table(rows: Sequence[SizeFigures]) -> str:
    """The libcosim comparison table: one line per N."""
    return _grid(_LC_HEADER, [_lc_row(f) for f in rows])


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if math.isfinite(a) and math.isfinite(b) and b > 0 else "-"


def _per_agent_step(loop_s: float, f: SizeFigures) -> float:
    return 1e6 * loop_s / (f.n * f.n_steps)


def growth_exponent(rows: Sequence[SizeFigures], *, before: bool = False,
                    n_min: int = 64) -> float:
    """Least-squares slope of log(loop CPU time per step) against log(N) for N >= n_min
    (1.0: cost linear in N, flat per agent-step); NaN with fewer than two sizes."""
    pts = [(math.log(f.n), math.log((f.py_loop_cpu_s if before else f.loop_cpu_s) / f.n_steps))
           for f in rows if f.n >= n_min]
    pts = [p for p in pts if math.isfinite(p[1])]
    if len(pts) < 2:
        return math.nan
    x, y = np.array(pts).T
    return float(np.polyfit(x, y, 1)[0])


def format_goal_table(rows: Sequence[SizeFigures]) -> str:
    """The issue's goal table: before (the Python reference path) and after (the C
    loop) per N, measured in this invocation."""
    def line(goal: str, when: str, values: list[str]) -> tuple[str, ...]:
        return (goal, when, *values)

    lc_cpu = [f.libcosim.cpu_s if f.libcosim and not f.libcosim.error else math.nan for f in rows]
    threads = rows[0].threads if rows else 1
    body = [
        line("master/raw CPU (<= 1.2)", "before", [_ratio(f.py_loop_cpu_s, f.raw_cpu_s) for f in rows]),
        line("", "after", [_ratio(f.loop_cpu_s, f.raw_cpu_s) for f in rows]),
        line("lc/twin CPU (>= 2)", "before", [_ratio(c, f.py_twin_loop_cpu_s) for c, f in zip(lc_cpu, rows)]),
        line("", "after", [_ratio(c, f.twin_loop_cpu_s) for c, f in zip(lc_cpu, rows)]),
        line("lc/raw CPU (lc/twin of a free master)", "", [_ratio(c, f.raw_cpu_s)
                                                           for c, f in zip(lc_cpu, rows)]),
        line("loop us/agent-step CPU (flat)", "before",
             [f"{_per_agent_step(f.py_loop_cpu_s, f):.2f}" for f in rows]),
        line("", "after", [f"{_per_agent_step(f.loop_cpu_s, f):.2f}" for f in rows]),
        line("RTF 1 thread CPU (>= 1)", "before", [_ratio(f.simulated_s, f.py_loop_cpu_s) for f in rows]),
        line("", "after", [_ratio(f.simulated_s, f.loop_cpu_s) for f in rows]),
        line(f"RTF {threads} threads wall (>= 1)", "after",
             [_ratio(f.simulated_s, f.thr_loop_s) for f in rows]),
        line(f"{threads} threads / 1 thread wall", "after", [_ratio(f.loop_s, f.thr_loop_s) for f in rows]),
        line(f"{threads} threads / 1 thread on-CPU (busiest thread)", "after",
             [_ratio(f.loop_busiest_s, f.thr_busiest_s) for f in rows]),
        line(f"{threads} threads: run-queue delay / wall", "after",
             [_ratio(f.thr_wait_s, f.thr_loop_s) for f in rows]),
        line(f"{threads} threads: others' CPU [cores]", "after",
             [f"{f.thr_others_cores:.2f}" if math.isfinite(f.thr_others_cores) else "-"
              for f in rows]),
    ]
    grid = _grid(("goal", "", *(f"N={f.n}" for f in rows)), body)
    exps = (f"growth exponent of the loop CPU time in N from 64 up (<= 1.05): before "
            f"{growth_exponent(rows, before=True):.3f}, after {growth_exponent(rows):.3f}")
    return f"{grid}\n{exps}"


def count_growth(counts: Sequence[CountFigures]) -> str:
    """The growth exponents of the callgrind counts in N (1.0: flat per agent-step)."""
    if len(counts) < 2:
        return ""
    x = np.log([c.n for c in counts])
    def slope(v: list[float]) -> float:
        return 1.0 + float(np.polyfit(x, np.log(np.maximum(v, 1e-9)), 1)[0])
    return (f"growth exponent in N (1.0 = flat per agent-step) for N = {counts[0].n}-{counts[-1].n}: "
            f"instructions {slope([c.instructions for c in counts]):.3f}, D1 misses "
            f"{slope([c.d1_misses for c in counts]):.3f} (the LL misses jump where the hot set "
            "outgrows the 1 MiB L2: no exponent)")


def _setup_line(rows: Sequence[SizeFigures]) -> str:
    """The whole set-up before the loop per N: scenario + structure, and the instantiation."""
    if not rows:
        return ""
    sizes = ", ".join(str(f.n) for f in rows)
    build = ", ".join(f"{f.build_s:.2f}" for f in rows)
    inst = ", ".join(f"{f.setup_s:.2f}" for f in rows)
    per = ", ".join(f"{1e6 * (f.build_s + f.setup_s) / f.n:.0f}" for f in rows)
    return (f"set-up [s] for N = {sizes}: scenario + structure {build}; instantiation {inst}; "
            f"us per agent {per} (constant = linear in N)")


def _distance(rows: Sequence[SizeFigures]) -> str:
    """How far the largest N measured on threads is from real time, and what 10,000 agents need."""
    big = [f for f in rows if math.isfinite(f.thr_loop_s)]
    if not big:
        return ""
    f = big[-1]
    rate = f.n * f.n_steps / f.thr_loop_s  # agent-steps per wall second on the threads
    need = 10_000 / COMM_STEP
    return (f"goal distance: N = {f.n} on {f.threads} threads ran at RTF {f.real_time_factor_threads:.2f} "
            f"({rate:,.0f} agent-steps/s; real time needs {f.n / COMM_STEP:,.0f}); 10,000 agents in "
            f"real time need {need:,.0f} agent-steps/s: {need / rate:.1f}x this rate")


def _linearity(rows: Sequence[SizeFigures]) -> str:
    """Loop cost per agent-step [us] for every N: constant = cost linear in N."""
    if not rows:
        return ""
    wall = ", ".join(f"{1e6 * f.loop_s / (f.n * f.n_steps):.1f}" for f in rows)
    cpu = ", ".join(f"{1e6 * f.loop_cpu_s / (f.n * f.n_steps):.1f}" for f in rows)
    sizes = ", ".join(str(f.n) for f in rows)
    return (f"niswarm loop cost per agent-step [us] for N = {sizes}: wall {wall}; CPU {cpu} "
            "(constant = cost linear in N)")


def _notes(rows: Sequence[SizeFigures], *, one_cpu: bool) -> list[str]:
    notes = [
        "wall/sim = niswarm loop wall s per simulated s; RTF = simulated s / loop wall s "
        "(> 1 is faster than real time), (CPU) = simulated s / loop CPU s (single-threaded: "
        "what one undisturbed core would reach); setup (2N instantiations) is not in the loop.",
        "master/raw = niswarm loop time / bare ctypes fmi2DoStep loop over the same FMUs, "
        "N and steps (1.00 = a master that costs nothing); (CPU) = the same with process "
        "CPU times, less disturbed by other jobs on a shared machine.",
        "us/doStep = mean bare fmi2DoStep call [us] (plants and controllers together).",
        "threads / 1 thread on-CPU = 1 thread's on-CPU time / the busiest thread's "
        "(schedstat): the wall ratio with nothing else running; run-queue delay / wall and "
        "others' CPU [cores] say how far the wall ratio was from it (other jobs).",
        "libcosim system: same FMUs, 6N one-to-one connections, each controller's xi wired "
        "from ITS OWN plant's pos - the graph sum, formation and target are OMITTED "
        "(libcosim cannot sum signals without an extra FMU); no libcosim observer.",
        "lc/ns = libcosim simulate_until time / niswarm loop time on the full ring system "
        "(niswarm does more work); lc/twin = the same against niswarm (Jacobi) running "
        "libcosim's own-position system (N one-agent groups pinned to a target at the "
        "origin: xi_i = y_i exactly) - the like-for-like ratio. > 1: niswarm faster.",
        "lc/raw = libcosim CPU time / the bare doStep loop's CPU time (same FMUs, N, steps): "
        "the lc/twin a master costing nothing beyond the doSteps would reach - its ceiling.",
        f"libcosim child {'pinned to one CPU' if one_cpu else 'free to use every CPU'}; "
        "'CPU' = its process CPU time (all threads).",
    ]
    failed = [f"N = {f.n}: {f.libcosim.error}" for f in rows if f.libcosim and f.libcosim.error]
    if failed:
        notes.append("libcosim failures: " + "; ".join(failed))
    return notes


def _machine() -> str:
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return f"python {sys.version.split()[0]}, {cpus} CPU(s) available, load average {load}"


# --------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", help=f"agent counts (default {FULL_SIZES})")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_DURATION} s simulated, sizes {QUICK_SIZES} unless --sizes")
    p.add_argument("--duration", type=float, help="simulated seconds for every size "
                   "(default: 2 s for N <= 64, 1 s for N <= 256, 0.5 s above)")
    p.add_argument("--repeats", type=int, default=2, help="runs per size; the minimum is kept")
    p.add_argument("--no-libcosim", action="store_true", help="skip the libcosimpy comparison")
    p.add_argument("--libcosim-all-cpus", action="store_true",
                   help="let libcosim's worker threads use every CPU (default: pinned to one)")
    p.add_argument("--threads", type=int, default=2,
                   help="also time the C loop on this many threads (default 2; 1: skip)")
    p.add_argument("--no-before", action="store_true",
                   help="skip the Python reference path (the 'before' figures)")
    p.add_argument("--count-sizes", type=int, nargs="+",
                   help=f"agent counts for the callgrind counts (default {COUNT_SIZES}; "
                        f"--quick: {QUICK_COUNT_SIZES})")
    p.add_argument("--no-counts", action="store_true", help="skip the callgrind counts")
    p.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    p.add_argument("--fmu-dir", type=Path, help="use quadcopter.fmu and sni_controller.fmu "
                   "from this folder instead of building them")
    p.add_argument("--libcosim-child", action="store_true", help=argparse.SUPPRESS)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.libcosim_child:
        return _child_main()
    if args.repeats < 1:
        raise SystemExit(f"'--repeats' must be >= 1 (got {args.repeats})")
    sizes = tuple(args.sizes or (QUICK_SIZES if args.quick else FULL_SIZES))
    one_cpu = not args.libcosim_all_cpus
    print(f"cosim_scaling: {_machine()}", flush=True)
    rows: list[SizeFigures] = []
    counts: list[CountFigures] = []
    with tempfile.TemporaryDirectory(prefix="niswarm-scaling-") as tmp:
        fmus = (build_benchmark_fmus(Path(tmp) / "fmus") if args.fmu_dir is None
                else prebuilt_fmus(args.fmu_dir))
        if not args.no_counts and callgrind_available():
            for n in args.count_sizes or (QUICK_COUNT_SIZES if args.quick else COUNT_SIZES):
                counts.append(count_size(n, plant_fmu=fmus.plants[PlantKind.QUADCOPTER].path,
                                         controller_fmu=fmus.controller.path,
                                         include=fmi_header_dir()))
                print(f"  counts N = {n}: done", flush=True)
            print()
            print(format_count_table(counts))
            print(count_growth(counts))
            print()
        elif not args.no_counts:
            print("callgrind counts skipped: valgrind or gcc not found")
        for n in sizes:
            duration = args.duration or (QUICK_DURATION if args.quick else default_duration(n))
            t0 = time.perf_counter()
            rows.append(measure_size(n, duration=duration, fmus=fmus, workdir=Path(tmp),
                                     repeats=args.repeats, libcosim=not args.no_libcosim,
                                     libcosim_one_cpu=one_cpu, threads=args.threads,
                                     before=not args.no_before))
            print(f"  N = {n}: done in {time.perf_counter() - t0:.1f} s", flush=True)
    print()
    print(format_goal_table(rows))
    print()
    print(format_table(rows))
    print()
    if not args.no_libcosim:
        print(format_libcosim_table(rows))
        print()
    for line in [_linearity(rows), _setup_line(rows), _distance(rows), *_notes(rows, one_cpu=one_cpu)]:
        if line:
            print(line)
    if args.json:
        args.json.write_text(json.dumps({"sizes": [asdict(f) for f in rows],
                                         "counts": [asdict(c) for c in counts]}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
