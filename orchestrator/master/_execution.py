"""The execution: slaves + stages + an algorithm.

Runtime state lives here (slaves, buffers, the step counter); the configuration lives
in the frozen :class:`~niswarm.orchestrator.master.SystemStructure`, the features in
stages (``_stage.py``), the choice of a step loop in the step plan (``_plan.py``).

Call order (libcosim's, written down): :meth:`Execution.run` instantiates every slave,
makes the step plan, calls each observer's ``on_start``, runs every stage's action at
point -1, then for every communication point ``k = 0 .. n_steps`` (``t_k = t0 + k h``):

1. ``algorithm.exchange(execution, k)`` — reads and writes through the phase methods
   (:meth:`~Execution.read_plants` with the WORLD stages, then the MEASURED stages, :meth:`~Execution.compute_xi`
   with the XI stage, :meth:`~Execution.write_xi`, :meth:`~Execution.read_u`,
   :meth:`~Execution.write_u` with the COMMAND, PLANT_COMMAND and PLANT_INPUTS stages);
2. every observer's ``on_step`` with a :class:`StepEvent` (read-only views), then the
   events the stages report for the points seen (``events(upto)``, e.g. a crash);
3. every stage's timed action at ``k`` (``act``);
4. ``algorithm.advance(execution, k)`` (not after the last point): every slave from t_k
   to t_{k+1};

then frees every slave and stage and calls each observer's ``on_end`` with the
:class:`RunStatus`.  On a C path the same happens inside ``niswarm_loop_run`` for many
points at a time (never past an action point), bit-identical.
"""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from niswarm.models import ATTITUDE_OUTPUTS, COMMAND_INPUTS, POSITION_OUTPUTS, THRUST_OUTPUTS

from ._algorithm import Algorithm, AlgorithmKind, JacobiAlgorithm, SequentialAlgorithm
from ._batch import (
    BatchLibrary,
    LoopFailure,
    LoopPhase,
    NativeLoop,
    PlantPorts,
    RealBatch,
    RealCall,
    StepBatch,
    callable_from_c,
    port_addresses,
)
from ._events import BlockEvent, FailureCause, Observer, RunStatus, StartEvent, StatusKind, StepEvent
from ._guards import DivergenceError, NotFiniteError, check_positions
from ._interrupt import interrupted_status
from ._plan import LoopPath, StepPlan, plan_steps
from ._proxy import FmuCrashed, SlaveFactory
from ._slave import FmuError, FmuUnit, PortBlock
from ._slave_protocol import SlaveProtocol
from ._stage import (
    AgentFailed,
    CommandPoint,
    GraphChanged,
    Measurement,
    NativeKernel,
    Signal,
    WorldPoint,
    XiPoint,
    stage_signal,
)
from ._structure import SystemStructure
from ._units import FmuUnitCache

__all__ = ["Execution"]

CONTROLLER_INPUTS = ("xi.x", "xi.y", "xi.z")
CONTROLLER_OUTPUTS = ("u.x", "u.y", "u.z")

_CHUNK = 1024  # communication points of h(t), r(t) evaluated at once
_U_NOT_FINITE = "command u is not finite (NaN or inf)"
_BLOCK_AGENT_POINTS = 1 << 16  # agent-points per C call in block mode (≈ 9 MB of buffers)


def _read_only(array: NDArray[np.float64]) -> NDArray[np.float64]:
    view = array.view()
    view.flags.writeable = False
    return view


def _graph_offsets(L_f: object, L_tau: object, h: NDArray[np.float64],
                   r: NDArray[np.float64]) -> NDArray[np.float64]:
    """b_k = L_tau r_k - L_f h_k for every point of a chunk: h (n, m, 3), r (n, tau, 3) ->
    (n, m, 3), C-contiguous.  One sparse product per matrix with the points side by side
    as columns; each element is summed in the same order as a per-point product, so the
    bits are those of ``L_tau @ r[k] - L_f @ h[k]``."""
    n, m = h.shape[0], h.shape[1]

    def columns(a: NDArray[np.float64]) -> NDArray[np.float64]:  # (n, rows, 3) -> (rows, n*3)
        return np.ascontiguousarray(a.transpose(1, 0, 2)).reshape(a.shape[1], n * 3)

    b = L_tau @ columns(r) - L_f @ columns(h)
    return np.ascontiguousarray(np.asarray(b).reshape(m, n, 3).transpose(1, 0, 2))


def _cause(error: FmuError) -> FailureCause:
    """The kind of an FMU error (what ``RunStatus.cause`` records)."""
    if isinstance(error, NotFiniteError):
        return FailureCause.NOT_FINITE
    if isinstance(error, FmuCrashed) and error.out_of_memory:
        return FailureCause.MEMORY
    return FailureCause.DIVERGED if isinstance(error, DivergenceError) else FailureCause.FMU


def _initialise(slave: SlaveProtocol, params: dict[str, float] | Any, t0: float, t_end: float) -> None:
    """Instantiate, set parameters (every name must exist), initialise."""
    slave.instantiate()
    slave.setup(start_time=t0, stop_time=t_end)
    refs = slave.unit.value_references
    missing = sorted(k for k in params if slave.variable_name(k) not in refs)
    if missing:
        raise FmuError(slave.name, "set parameters", t0,
                       f"{slave.unit.path.name} has no parameter(s) {missing}")
    slave.set_reals(params)
    slave.enter_initialization()
    slave.exit_initialization()


def _cores() -> int:
    """The CPUs this process may run on (the default threads' upper bound)."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)


def _deprecated_stages(**given: object) -> list[object]:
    out = []
    for name, stage in given.items():
        if stage is not None:
            warnings.warn(f"Execution({name}=...) is deprecated: pass it in 'stages'",
                          DeprecationWarning, stacklevel=3)
            out.append(stage)
    return out


class _NativeContext:
    """What a stage's ``native(context)`` gets (``_stage.NativeContext``)."""

    def __init__(self, lib: BatchLibrary, roles: dict[str, list[SlaveProtocol]],
                 outputs: tuple[str, ...]) -> None:
        self._lib, self._roles, self.m = lib, roles, len(roles["plant"])
        self.outputs = outputs

    def kernel(self, name: str) -> int | None:
        return self._lib.kernel(name)

    def plant_ports(self, ports: Sequence[str], *, write: bool) -> PlantPorts:
        return self.role_ports("plant", ports, write=write)

    def role_ports(self, role: str, ports: Sequence[str], *, write: bool) -> PlantPorts:
        slaves = self._roles[role]
        return port_addresses(slaves, [x.block(ports) for x in slaves],
                              RealCall.SET if write else RealCall.GET)


class Execution:
    """Slaves (per agent: a controller, a plant, and an on-board estimator when the
    structure has one: :meth:`AgentSlaves.roles`) + stages + an algorithm.

    A stage with a ``role`` attribute (e.g. ``"estimator"``) hands values over to the
    slaves of that role: the execution gives it their instances, one per agent in
    structure order, through ``stage.attach(slaves)`` once they are initialised (before
    ``native``); they step with every other slave and are freed with them.

    Args:
        structure: what to run.
        workdir: a folder for extracted FMUs.
        algorithm: the master algorithm (default :class:`SequentialAlgorithm`).
        observers: called in order at start, at every point and at the end.
        stages: what changes the signals between slaves (``_stage.py``), each on its
            signal, in order; at most one on :attr:`Signal.XI`.
        manipulators: deprecated (measurement stages before stages had signals): appended
            to ``stages``.
        loop: force a step loop (``LoopPath.PYTHON``: the reference); None: the fastest
            one this run allows (:attr:`plan` says which and every reason).
        threads: threads stepping disjoint sets of FMU instances between exchanges (C
            paths only; bit-identical to one thread); None (the default): one per core
            from ``AUTO_THREADS_MIN_AGENTS`` (64) agents up, else one (``_plan.py``).
        units: FMU files already opened by earlier runs (:class:`FmuUnitCache`, e.g. the
            cases of one sweep task); None: open each into ``workdir``.
        wind, links, failures, downlink: deprecated; pass them in ``stages``.

    Raises:
        ValueError: ``threads`` < 1, or more than one XI stage.
        TypeError: an object in ``stages`` that is no stage.
    """

    def __init__(self, structure: SystemStructure, *, workdir: Path,
                 algorithm: Algorithm | None = None,
                 observers: Sequence[Observer] = (),
                 stages: Sequence[object] = (),
                 manipulators: Sequence[object] = (),
                 loop: LoopPath | None = None, threads: int | None = None,
                 units: FmuUnitCache | None = None,
                 wind: object | None = None, links: object | None = None,
                 failures: object | None = None, downlink: object | None = None) -> None:
        if threads is not None and not (isinstance(threads, int) and threads >= 1):
            raise ValueError(f"'threads' must be an integer >= 1 (got {threads!r})")
        self.structure = structure
        if manipulators:
            warnings.warn("Execution(manipulators=...) is deprecated: pass them in 'stages'",
                          DeprecationWarning, stacklevel=2)
        self.stages = (*stages, *manipulators, *_deprecated_stages(
            wind=wind, links=links, failures=failures, downlink=downlink))
        by_signal = {sig: tuple(s for s in self.stages if stage_signal(s) is sig) for sig in Signal}
        if len(by_signal[Signal.XI]) > 1:
            raise ValueError(f"at most one stage computes xi (got {len(by_signal[Signal.XI])})")
        self._on = by_signal
        self._actions = tuple(s for s in self.stages if callable(getattr(s, "action_points", None)))
        self._reporters = tuple(s for s in self.stages if callable(getattr(s, "events", None)))
        self._action_points = sorted({int(k) for s in self._actions for k in s.action_points()})
        self._L_f, self._L_tau = structure.L_f, structure.L_tau  # the graph in force
        self.requested_threads = threads
        self.requested_loop = LoopPath(loop) if loop is not None else None
        self._plan = StepPlan(LoopPath.PYTHON, ("not started",), 1, "not started")
        self._native: NativeLoop | None = None
        self.algorithm = algorithm or SequentialAlgorithm()
        self.observers = tuple(observers)
        self.workdir = workdir
        m, tau = structure.m, len(structure.topology.targets)
        self._y, self._xi, self._u, self._h = (np.zeros((m, 3)) for _ in range(4))
        self._applied = np.zeros((m, 3))  # what every plant applies now (C shares it)
        self._unguarded = np.zeros(m, dtype=np.uint8)  # C shares it
        self._y_measured = self._y  # the same array unless a stage measures differently
        self._r = np.zeros((tau, 3))
        self._units: dict[Path, FmuUnit] = {}  # this run's (fmu_hashes reports them)
        self._unit_cache = units
        self._factory = SlaveFactory(workdir)  # in process, or in a worker process per FMU
        #: (bytes, huge pages taken) of the instance arena once instantiated (None: no arena)
        self.instance_memory: tuple[int, bool] | None = None
        self._roles: dict[str, list[SlaveProtocol]] = {"controller": [], "plant": []}  # by role, agent order
        self._plants, self._controllers = self._roles["plant"], self._roles["controller"]
        self._in_step_order: list[SlaveProtocol] = []
        self._batched = False
        self._inputs: list[tuple[object, RealBatch]] = []
        self._sensor_out: RealBatch | None = None  # plant outputs stages ask for
        self._sensor_names: tuple[str, ...] = ()
        self._chunk_start, self._chunk_b = 0, np.zeros((0, m, 3))
        self._chunk_h, self._chunk_r = np.zeros((0, m, 3)), np.zeros((0, tau, 3))
        self._extras: tuple[str, ...] = ()
        self._extra = np.zeros((m, 0))
        self._k = 0
        self._observed = -1  # the last point every observer has seen (the results end there)
        self._loop_start: float | None = None
        self._loop_wall = 0.0
        self._views = tuple(_read_only(a) for a in (self._y, self._xi, self._u, self._h, self._r))
        self._applied_view = _read_only(self._applied)

    # ------------------------------------------------------------------ what it is doing
    @property
    def k(self) -> int:
        """The current communication point index."""
        return self._k

    @property
    def batched(self) -> bool:
        """Whether FMI calls go through the compiled batch loop (else a Python loop)."""
        return self._batched

    @property
    def plan(self) -> StepPlan:
        """How the run steps, and every reason (made by :meth:`instantiate`)."""
        return self._plan

    @property
    def loop_path(self) -> LoopPath:
        """The step loop that ran (or runs); see :class:`LoopPath`."""
        return self._plan.path

    @property
    def loop_path_reason(self) -> str:
        """Every reason for :attr:`loop_path`, in one line."""
        return self._plan.reason

    @property
    def threads(self) -> int:
        """Threads that step the FMU instances (1 unless the C loop runs with more)."""
        return self._plan.threads

    @property
    def threads_reason(self) -> str:
        """Why :attr:`threads` is what it is (e.g. an FMU that forbids it)."""
        return self._plan.threads_reason

    @property
    def extras(self) -> tuple[str, ...]:
        """Extra plant outputs recorded per agent (attitude, thrusts), once instantiated."""
        return self._extras

    @property
    def slaves(self) -> tuple[SlaveProtocol, ...]:
        """Every instance once instantiated, in step order: per agent its controller, its
        plant, then its estimator (if any)."""
        return tuple(self._in_step_order)

    def role_slaves(self, role: str) -> tuple[SlaveProtocol, ...]:
        """The instances of ``role`` (``"plant"``, ``"controller"``, ``"estimator"``), in
        agent order (empty when no agent has that role)."""
        return tuple(self._roles.get(role, ()))

    def fmu_hashes(self) -> dict[str, str]:
        """sha256 of every FMU file opened (by the slaves and by the stages), by path."""
        out = {str(unit.path): unit.sha256 for unit in self._units.values()}
        for stage in self.stages:
            hashes = getattr(stage, "fmu_hashes", None)
            if callable(hashes):
                out |= hashes()
        return out

    def status_detail(self, steps_completed: int) -> str:
        """What the stages say of a completed run (e.g. its agent failures), in one line."""
        parts = [detail(steps_completed) for s in self.stages
                 if callable(detail := getattr(s, "status_detail", None))]
        return "; ".join(p for p in parts if p)

    # ------------------------------------------------------------------ set-up
    def _unit(self, path: Path) -> FmuUnit:
        if path not in self._units:
            try:
                self._units[path] = (self._unit_cache.open(path) if self._unit_cache is not None
                                     else FmuUnit.open(path, workdir=self.workdir))
            except (OSError, ValueError) as exc:  # unreadable, unsafe or not FMI 2.0 CS
                raise FmuError(path.name, "open FMU", None, str(exc)) from exc
        return self._units[path]

    def _plant_extras(self) -> tuple[str, ...]:
        """Attitude and thrust outputs, recorded when every plant has them."""
        extras: tuple[str, ...] = ()
        plants = {(a.plant.path, tuple(sorted(a.plant.ports.items()))): a.plant
                  for a in self.structure.agents}  # one per FMU and port mapping
        for group in (ATTITUDE_OUTPUTS, THRUST_OUTPUTS):
            if all(all(plant.variable_name(p) in self._unit(plant.path).value_references
                       for p in group) for plant in plants.values()):
                extras += group
        return extras

    def instantiate(self) -> None:
        """Start every slave, group each phase's calls into one batch, make the step plan."""
        s = self.structure
        t_end = s.time(s.n_steps)
        self._extras = self._plant_extras()
        self._output_names = (*POSITION_OUTPUTS, *self._extras)  # what the plants' block reads
        plants, controllers = self._plants, self._controllers
        # niswarm's own FMUs place their instances in one arena, in this (the stepping) order
        arena = BatchLibrary.load().instance_arena() if any(
            c.arena for spec in s.agents for _, c in spec.roles()) else None
        try:
            for spec in s.agents:
                for role, choice in spec.roles():
                    slave = self._factory.make(self._unit(choice.path), choice, f"{spec.name}.{role}",
                                               memory=arena)
                    self._roles.setdefault(role, []).append(slave)  # filled as they start: freed on failure
                    self._in_step_order.append(slave)
                    _initialise(slave, choice.parameters, s.t0, t_end)
        finally:
            if arena is not None:
                self.instance_memory = (arena.bytes, arena.huge_pages)
                arena.release()  # its memory goes with the last instance freed
        self._attach_roles()
        # the C loop cannot call into a worker process: then the Python (reference) path
        lib = (BatchLibrary(None, None) if self._factory.out_of_process
               else BatchLibrary.load())
        self._batched = lib.compiled
        self._plant_out = RealBatch(lib, RealCall.GET, plants,
                                    [p.block(list(self._output_names)) for p in plants])
        self._plant_in = RealBatch(lib, RealCall.SET, plants,
                                   [p.block(COMMAND_INPUTS) for p in plants])
        self._ctrl_in = RealBatch(lib, RealCall.SET, controllers,
                                  [c.block(CONTROLLER_INPUTS) for c in controllers])
        self._ctrl_out = RealBatch(lib, RealCall.GET, controllers,
                                   [c.block(CONTROLLER_OUTPUTS) for c in controllers])
        self._inputs = [(st, RealBatch(lib, RealCall.SET, plants, [p.block(st.inputs) for p in plants]))
                        for st in self._on[Signal.PLANT_INPUTS]]
        self._sensor_names = tuple(dict.fromkeys(
            n for st in self._on[Signal.MEASURED] for n in getattr(st, "plant_outputs", ())))
        if self._sensor_names:
            self._sensor_out = RealBatch(lib, RealCall.GET, plants,
                                         [p.block(self._sensor_names) for p in plants])
        self._step = StepBatch(lib, self.slaves)
        self._extra = _read_only(self._plant_out.values[:, 3:])  # its buffer is never reallocated
        kernels = self._kernels(lib)
        self._plan = self._make_plan(lib, kernels)
        if self._plan.path is not LoopPath.PYTHON:
            self._native = NativeLoop(
                lib, plant_out=self._plant_out, plant_in=self._plant_in, ctrl_in=self._ctrl_in,
                ctrl_out=self._ctrl_out, step=self._step, L_f=self._L_f, t0=s.t0, h=s.step,
                jacobi=self.algorithm.kind is AlgorithmKind.JACOBI, threads=self._plan.threads,
                position_bound=s.scenario.simulation.position_bound,
                kernels={sig: [kernels[id(st)] for st in self._on[sig]] for sig in Signal},
                applied=self._applied, unguarded=self._unguarded)

    def _attach_roles(self) -> None:
        """Give every stage with a ``role`` the instances of that role (one per agent)."""
        for st in self.stages:
            role = getattr(st, "role", None)
            if role is None:
                continue
            slaves = self._roles.get(role, [])
            if len(slaves) != self.structure.m:
                raise ValueError(f"stage {type(st).__name__} hands over to the {role!r} slaves, but "
                                 f"{len(slaves)} of {self.structure.m} agents have one")
            st.attach(tuple(slaves))

    def _kernels(self, lib: BatchLibrary) -> dict[int, NativeKernel]:
        """Every stage's C kernel (by ``id(stage)``); stages without one are left out."""
        if not lib.compiled:
            return {}
        out: dict[int, NativeKernel] = {}
        context = _NativeContext(lib, self._roles, self._output_names)
        for st in self.stages:
            native = getattr(st, "native", None)
            kernel = native(context) if callable(native) else None
            if kernel is not None:
                out[id(st)] = kernel
        return out

    def _make_plan(self, lib: BatchLibrary, kernels: dict[int, NativeKernel]) -> StepPlan:
        once = sorted(u.path.name for u in self._units.values()
                      if getattr(u.model_description.coSimulation,
                                 "canBeInstantiatedOnlyOncePerProcess", False))
        return plan_steps(
            requested=self.requested_loop, requested_threads=self.requested_threads,
            m=self.structure.m,
            out_of_process=[x.name for x in self.slaves if not callable_from_c(x)],
            compiled=lib.loop is not None or self._factory.out_of_process,  # else: not loaded
            python_stages=[type(st).__name__ for st in self.stages
                           if (id(st) not in kernels if lib.compiled
                               else not callable(getattr(st, "native", None)))],
            python_algorithm=(None if type(self.algorithm) in (SequentialAlgorithm, JacobiAlgorithm)
                              else type(self.algorithm).__name__),
            every_observer_takes_blocks=all(callable(getattr(o, "on_block", None))
                                            for o in self.observers),
            cores=_cores(),
            once_per_process=once)

    # ------------------------------------------------------------------ control (timed actions)
    def set_graph(self, L_f: Any, L_tau: Any) -> None:
        """From the next ξ on, the base station uses ``L_f`` and ``L_tau``."""
        self._L_f, self._L_tau = L_f, L_tau
        self._chunk_b = self._chunk_b[:0]  # b_k from the new graph on
        if self._native is not None:
            self._native.set_graph(L_f)

    def set_plant_input(self, agent: int, name: str, value: float) -> None:
        """Write ``value`` to plant ``agent``'s input ``name`` now."""
        block: PortBlock = self._plants[agent].block([name])
        block.values[:] = value
        self._plants[agent].time = self.structure.time(self._k)
        self._plants[agent].set_block(block)

    def unguard(self, agent: int) -> None:
        """Stop checking ``agent``'s position against ``position_bound``."""
        self._unguarded[agent] = 1

    def notify(self, event: GraphChanged | AgentFailed) -> None:
        """Give ``event`` to every observer that has ``on_event``."""
        for obs in self.observers:
            on_event = getattr(obs, "on_event", None)
            if callable(on_event):
                on_event(event)

    def _act(self, k: int) -> None:
        for st in self._actions:
            st.act(k, self)

    def _report(self, upto: int) -> None:
        """The events the stages report for points <= ``upto`` (seen by every observer)."""
        for st in self._reporters:
            for event in st.events(upto):
                self.notify(event)

    # ------------------------------------------------------------------ phases used by algorithms
    def read_plants(self) -> None:
        """y (and the extras: attitude, thrusts) from every plant, one batched call; then
        every MEASURED stage in order makes the measured positions."""
        t = self.structure.time(self._k)
        self._plant_out(t)
        if self._on[Signal.WORLD]:
            self._world(t)
        self._y[:] = self._plant_out.values[:, :3]
        guarded = self._y
        if self._unguarded.any():
            guarded = self._y.copy()
            guarded[self._unguarded.astype(bool)] = 0.0
        check_positions(guarded, bound=self.structure.scenario.simulation.position_bound,
                        agents=self.structure.agents, plants=self._plants, time=t)
        self._y_measured = self._y
        if self._on[Signal.MEASURED]:
            self._measure(t)

    def _world(self, t: float) -> None:
        """The plant outputs through every WORLD stage, in order, in place."""
        values = self._plant_out.values
        names = self._output_names
        out = values
        for stage in self._on[Signal.WORLD]:
            out = stage.world(WorldPoint(self._k, t, _read_only(out), names))
            if not (isinstance(out, np.ndarray) and out.shape == values.shape):
                raise TypeError(f"{type(stage).__name__}.world must return an array of "
                                f"shape {values.shape} (got {getattr(out, 'shape', type(out))})")
        if out is not values:
            values[:] = out

    def _measure(self, t: float) -> None:
        k, true = self._k, self._views[0]
        sensors = None
        if self._sensor_out is not None:
            self._sensor_out(t)
            sensors = _read_only(self._sensor_out.values)
        measured = true
        for stage in self._on[Signal.MEASURED]:
            out = stage.measure(Measurement(k, t, true, measured, self._applied_view, sensors,
                                            self._sensor_names))
            if not (isinstance(out, np.ndarray) and out.shape == self._y.shape):
                raise TypeError(f"{type(stage).__name__}.measure must return an array of "
                                f"shape {self._y.shape} (got {getattr(out, 'shape', type(out))})")
            measured = _read_only(out)
        self._y_measured = measured

    def write_xi(self) -> None:
        """xi_i to every controller, one batched call."""
        self._ctrl_in.values[:] = self._xi
        self._ctrl_in(self.structure.time(self._k))

    def read_u(self) -> None:
        """u_i from every controller, one batched call."""
        self._ctrl_out(self.structure.time(self._k))
        self._u[:] = self._ctrl_out.values
        if not np.isfinite(self._u).all():
            bad = int(np.flatnonzero(~np.isfinite(self._u).all(axis=1))[0])
            raise NotFiniteError(self._controllers[bad].name, "fmi2GetReal",
                           self.structure.time(self._k), _U_NOT_FINITE)

    def _chain(self, signal: Signal, command: NDArray[np.float64]) -> NDArray[np.float64]:
        k, t = self._k, self.structure.time(self._k)
        for stage in self._on[signal]:
            command = stage.command(CommandPoint(k, t, self._views[0], _read_only(command)))
        return command

    def write_u(self) -> None:
        """The command through the COMMAND stages (the command recorded), then the
        PLANT_COMMAND stages (what the plants apply) to every plant, one batched call; then
        every PLANT_INPUTS stage's inputs."""
        t = self.structure.time(self._k)
        if self._on[Signal.COMMAND]:
            self._u[:] = self._chain(Signal.COMMAND, self._u)
        self._applied[:] = self._chain(Signal.PLANT_COMMAND, self._u)
        self._plant_in.values[:] = self._applied
        self._plant_in(t)
        for stage, batch in self._inputs:
            batch.values[:] = stage.plant_inputs(self._k)
            batch(t)

    def compute_xi(self, k: int) -> None:
        """xi = L_f (y - h) + L_tau r = L_f y + b_k, with b_k = L_tau r(t_k) - L_f h(t_k)
        precomputed for a chunk of steps (it does not depend on the plants); y is the
        measured position.  With an XI stage (decentralised links), what it computes."""
        j = k - self._chunk_start
        if not 0 <= j < len(self._chunk_b):
            self._load_chunk(k)
            j = 0
        self._h[:] = self._chunk_h[j]
        self._r[:] = self._chunk_r[j]
        if self._on[Signal.XI]:
            self._on[Signal.XI][0].xi(XiPoint(k, self._y_measured, self._chunk_b[j]), self._xi)
            return
        np.add(self._L_f @ self._y_measured, self._chunk_b[j], out=self._xi)

    def _load_chunk(self, k: int) -> None:
        s = self.structure
        end = min(k + _CHUNK, s.n_steps + 1)
        ks = np.arange(k, end)
        t = s.t0 + ks * s.step  # t_k = t0 + k h, from the integer counter
        self._chunk_h, self._chunk_r = s.signals.formation(t), s.signals.targets(t)
        self._chunk_b = _graph_offsets(self._L_f, self._L_tau, self._chunk_h, self._chunk_r)
        self._chunk_start = k

    def step_all(self, k: int) -> None:
        """Every slave (in step order) from t_k to t_k + h, one batched call."""
        self._step(self.structure.time(k), self.structure.step)
        self._factory.flush()  # out-of-process steps run in parallel: their replies, here

    # ------------------------------------------------------------------ run
    def _event(self, k: int) -> StepEvent:
        y, xi, u, h, r = self._views
        measured = y if self._y_measured is self._y else self._y_measured
        return StepEvent(k, self.structure.time(k), y, measured, xi, u, h, r, self._extra)

    def _run_python(self, n: int) -> None:
        """The reference loop: the algorithm's phases, observers, actions, then every doStep."""
        points = set(self._action_points)
        for k in range(n + 1):
            self._k = k
            self.algorithm.exchange(self, k)
            self._observed = k  # delivered from here on (the recorder is the first observer)
            if self.observers:
                event = self._event(k)
                for obs in self.observers:
                    obs.on_step(event)
            if self._reporters:
                self._report(k)
            if k in points:
                self._act(k)
            if k < n:
                self.algorithm.advance(self, k)

    def _next_action(self, k: int) -> int:
        """The first action point >= ``k`` (a C call ends there), or a point past the end."""
        return next((p for p in self._action_points if p >= k), self.structure.n_steps + 1)

    def _run_native(self, n: int) -> None:
        """The C loop: points in calls of ``size`` (1 on :attr:`LoopPath.C_POINT`), never
        across a chunk of precomputed b_k or past an action point; observers and actions
        after each call."""
        m = self.structure.m
        size = 1 if self._plan.path is LoopPath.C_POINT else max(1, min(_CHUNK, _BLOCK_AGENT_POINTS // m))
        out = np.zeros((size, m, self._plant_out.k))
        xi, u, meas = np.zeros((size, m, 3)), np.zeros((size, m, 3)), np.zeros((size, m, 3))
        measures = bool(self._on[Signal.MEASURED])
        points = set(self._action_points)
        k = 0
        while k <= n:
            self._k = k
            j = k - self._chunk_start
            if not 0 <= j < len(self._chunk_b):
                self._load_chunk(k)
                j = 0
            count = min(size, n + 1 - k, len(self._chunk_b) - j, self._next_action(k) - k + 1)
            done, failure = self._native.run(k, count, self._chunk_b[j:], out, xi, u, meas)
            if done:
                self._k = self._observed = k + done - 1
                self._deliver(k, done, j, out, xi, u, meas if measures else None)
                if self._reporters:
                    self._report(self._k)
                if self._k in points:
                    self._act(self._k)
            k += done
            if failure is not None and failure.phase is LoopPhase.Y_CHECK:
                self._reference_point(k)  # the guard of the reference path decides
                if self._reporters:
                    self._report(k)
                if k in points:
                    self._act(k)
                k += 1
            elif failure is not None:
                self._k = failure.k
                self._raise(failure)

    def _reference_point(self, k: int) -> None:
        """Point ``k`` (every doStep to t_k already done) on the reference path: its
        exchange, then the observers."""
        self._k = k
        last = self._native.last_out  # the plant outputs of point k - 1 (Jacobi's xi)
        self._plant_out.values[:] = last
        self._y[:] = last[:, :3]
        measures = bool(self._on[Signal.MEASURED])
        self._y_measured = _read_only(self._native.last_meas) if measures else self._y
        self.algorithm.exchange(self, k)
        last[:] = self._plant_out.values  # for the C loop's next point
        self._native.last_meas[:] = self._y_measured
        self._observed = k
        if self._plan.path is LoopPath.C_POINT:
            event = self._event(k)
            for obs in self.observers:
                obs.on_step(event)
            return
        one = BlockEvent(k, 1, np.array([self.structure.time(k)]), *(
            _read_only(a[None]) for a in (self._y, self._y_measured, self._xi, self._u,
                                          self._h, self._r, self._plant_out.values[:, 3:])))
        for obs in self.observers:
            obs.on_block(one)

    def _deliver(self, k0: int, count: int, j: int, out: NDArray[np.float64],
                 xi: NDArray[np.float64], u: NDArray[np.float64],
                 meas: NDArray[np.float64] | None) -> None:
        """Points ``k0 ..`` just computed by C (``j``: their row in the chunk; ``meas``: the
        measured positions, None when they are the true ones) to observers."""
        last = count - 1  # the Python buffers hold the last point (timed actions read them)
        self._plant_out.values[:] = out[last]
        self._y[:], self._xi[:], self._u[:] = out[last, :, :3], xi[last], u[last]
        self._h[:], self._r[:] = self._chunk_h[j + last], self._chunk_r[j + last]
        if self._plan.path is LoopPath.C_POINT:
            self._y_measured = self._y if meas is None else _read_only(meas[0])
            event = self._event(k0)
            for obs in self.observers:
                obs.on_step(event)
            return
        s = self.structure
        y = _read_only(out[:count, :, :3])
        measured = y if meas is None else _read_only(meas[:count])
        block = BlockEvent(k0, count, s.t0 + np.arange(k0, k0 + count) * s.step, y, measured,
                           _read_only(xi[:count]), _read_only(u[:count]),
                           _read_only(self._chunk_h[j:j + count]),
                           _read_only(self._chunk_r[j:j + count]), _read_only(out[:count, :, 3:]))
        for obs in self.observers:
            obs.on_block(block)

    def _raise(self, failure: LoopFailure) -> None:
        """Raise the :class:`FmuError` the Python path raises for the same failure."""
        t = self.structure.time(failure.k)
        i, status = failure.index, failure.status
        if failure.phase is LoopPhase.DO_STEP:
            slave = self._step.slaves[i]
            slave.time = t
            slave.check("fmi2DoStep", status)
        elif failure.phase is LoopPhase.U_NOT_FINITE:
            raise NotFiniteError(self._controllers[i].name, "fmi2GetReal", t, _U_NOT_FINITE)
        elif failure.phase in (LoopPhase.GET_Y, LoopPhase.SET_XI, LoopPhase.GET_U, LoopPhase.SET_U):
            slaves, call = {LoopPhase.GET_Y: (self._plants, "fmi2GetReal"),
                            LoopPhase.SET_XI: (self._controllers, "fmi2SetReal"),
                            LoopPhase.GET_U: (self._controllers, "fmi2GetReal"),
                            LoopPhase.SET_U: (self._plants, "fmi2SetReal")}[failure.phase]
            slaves[i].time = t
            slaves[i].check(call, status)
        for kernel in self._native.kernels:  # a stage kernel's own FMI call: it names the instance
            if kernel.check is not None:
                kernel.check(i, status, t)
        raise FmuError(f"agent {self.structure.agent_names[i]}", f"{failure.phase.name.lower()} stage",
                       t, f"status {status}")

    def run(self) -> RunStatus:
        """Run to the end; FMU errors and Ctrl-C end the run with a status (partial
        results are kept); any other exception is a bug and is raised after every slave
        is freed and every observer has its ``on_end``."""
        status = RunStatus(StatusKind.COMPLETED, steps_completed=0)
        n = self.structure.n_steps
        bug: BaseException | None = None
        try:
            self.instantiate()
            start = StartEvent(self.structure, self._extras)
            self._loop_start = time.perf_counter()
            for obs in self.observers:
                obs.on_start(start)
            if -1 in self._action_points:
                self._act(-1)
            if self._native is None:
                self._run_python(n)
            else:
                self._run_native(n)
            status = RunStatus(StatusKind.COMPLETED, self.status_detail(n), steps_completed=n)
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM inside terminate_as_interrupt
            status = interrupted_status(exc, self.steps_saved, self._saved_time())
        except FmuError as exc:
            status = RunStatus(StatusKind.FAILED, str(exc), self.steps_saved, _cause(exc))
        except MemoryError as exc:  # still save what we have
            status = RunStatus(StatusKind.FAILED, f"MemoryError at t = "
                               f"{self.structure.time(self._k):.6g} s: {exc}", self.steps_saved,
                               FailureCause.MEMORY)
        except Exception as exc:  # a bug (in niswarm, a stage or an observer): raised below
            status = RunStatus(StatusKind.FAILED, f"{type(exc).__name__} at t = "
                               f"{self.structure.time(self._k):.6g} s: {exc}", self.steps_saved,
                               FailureCause.BUG)
            bug = exc
        finally:
            if self._loop_start is not None:
                self._loop_wall = time.perf_counter() - self._loop_start
            self.free()
        if self._reporters and self._observed >= 0:
            self._report(self._observed)  # a stop between a C call and its report
        for obs in self.observers:
            obs.on_end(status)
        if bug is not None:
            raise bug
        return status

    @property
    def steps_saved(self) -> int:
        """Steps whose end point was delivered to the observers: the recorder (the first
        observer of a run) holds points 0 .. this one (0 also when not even point 0 was);
        what a run stopped from outside (``niswarm.orchestrator``'s exit guard and signal
        watchdog) saves."""
        return max(self._observed, 0)

    def _saved_time(self) -> float:
        """The time of the last point every observer has seen (t0 before the first)."""
        return self.structure.time(self.steps_saved)

    @property
    def loop_wall_time_s(self) -> float:
        """Wall time [s] of the stepping loop (from the observers' ``on_start`` to the last
        communication point; instantiation excluded): the real-time factor's denominator."""
        return self._loop_wall

    def free(self) -> None:
        """Terminate and free every instance (:meth:`run` does this itself; for callers
        that called :meth:`instantiate` directly)."""
        if self._native is not None:
            self._native.close()  # worker threads stop before any instance is freed
        for stage in self.stages:
            close = getattr(stage, "close", None)
            if callable(close):
                close()
        for slave in self._in_step_order:
            try:
                slave.terminate()
            except FmuError:
                pass  # the run's status already says what failed; free the instance anyway
            slave.free()
        self._factory.close()
