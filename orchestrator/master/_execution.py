"""The execution: FMU instances of a system structure, stepped by an algorithm.

Runtime state lives here (slaves, buffers, the step counter); the configuration lives
in the frozen :class:`~niswarm.orchestrator.master.SystemStructure`.

Call order (libcosim's, written down): :meth:`Execution.run` instantiates every slave,
calls each observer's ``on_start``, then for every communication point
``k = 0 .. n_steps`` (``t_k = t0 + k h``):

1. ``algorithm.exchange(execution, k)`` — reads and writes through the phase methods
   (:meth:`~Execution.read_plants`, :meth:`~Execution.compute_xi`, ...); inside
   :meth:`~Execution.read_plants` every manipulator, in order, turns the true positions
   into what the base station measures;
2. every observer's ``on_step`` with a :class:`StepEvent` (read-only views);
3. ``algorithm.advance(execution, k)`` (not after the last point): every slave from t_k
   to t_{k+1};

then frees every slave and calls each observer's ``on_end`` with the :class:`RunStatus`.
The buffers are private: observers and manipulators see read-only views.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from niswarm.models import (
    ATTITUDE_OUTPUTS,
    COMMAND_INPUTS,
    MOTOR_INPUT,
    POSITION_OUTPUTS,
    THRUST_OUTPUTS,
    WIND_INPUTS,
)

from ._algorithm import Algorithm, AlgorithmKind, JacobiAlgorithm, SequentialAlgorithm
from ._batch import (
    BatchLibrary,
    LoopFailure,
    LoopPhase,
    NativeLoop,
    NativeStage,
    RealBatch,
    RealCall,
    StepBatch,
    callable_from_c,
)
from ._failures import AgentFailures
from ._guards import check_positions
from ._interrupt import interrupt_reason
from ._proxy import SlaveFactory
from ._slave import FmuError, FmuUnit, Slave
from ._structure import SystemStructure

if TYPE_CHECKING:
    from ._downlink import CommandDownlink
    from ._links import LinkNetwork

__all__ = ["BlockEvent", "Execution", "LoopPath", "Manipulator", "Measurement", "Observer",
           "RunStatus", "StartEvent", "StatusKind", "StepEvent", "WindSource"]

CONTROLLER_INPUTS = ("xi.x", "xi.y", "xi.z")
CONTROLLER_OUTPUTS = ("u.x", "u.y", "u.z")


_CHUNK = 1024  # communication points of h(t), r(t) evaluated at once
_U_NOT_FINITE = "command u is not finite (NaN or inf)"
_BLOCK_AGENT_POINTS = 1 << 16  # agent-points per C call in block mode (≈ 9 MB of buffers)


class LoopPath(enum.StrEnum):
    """Which step loop ran (``run.json``'s ``loop_path``).

    ``PYTHON`` is the reference: the algorithm's phase methods, one batched call per
    phase.  ``C_POINT`` makes one C call per communication point (the whole exchange and
    every doStep) and calls observers' ``on_step``; ``C_BLOCK`` runs many points per C call
    and gives observers :class:`BlockEvent` s (every observer has ``on_block``).  Both C
    paths are bit-identical to ``PYTHON`` (tests/test_loop_paths.py).
    """

    PYTHON = "python"
    C_POINT = "c-per-point"
    C_BLOCK = "c-block"


class StatusKind(enum.StrEnum):
    """How a run ended."""

    COMPLETED = "completed"
    INTERRUPTED = "interrupted"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class RunStatus:
    """How a run ended: ``kind``, a ``detail`` naming the instance and time, and the
    number of communication steps completed.  A completed run's ``detail`` lists its
    agent failures (``completed with failures: cf6 motor-stop at t = 20 s, ...``)."""

    kind: StatusKind
    detail: str = ""
    steps_completed: int = 0

    def __str__(self) -> str:
        if self.kind is StatusKind.COMPLETED and self.detail:
            return f"completed with failures: {self.detail}"
        return f"{self.kind.value}: {self.detail}" if self.detail else self.kind.value


def _read_only(array: NDArray[np.float64]) -> NDArray[np.float64]:
    view = array.view()
    view.flags.writeable = False
    return view


@dataclass(frozen=True, slots=True)
class StartEvent:
    """Given to ``Observer.on_start`` once every slave is initialised.

    Attributes:
        structure: the frozen system structure being run.
        extras: names of the extra plant outputs of each :class:`StepEvent` (``q.w`` ...
            ``q.z`` and ``thrust.1..4`` when every plant has them), in column order.
    """

    structure: SystemStructure
    extras: tuple[str, ...]


class StepEvent(NamedTuple):  # a NamedTuple: immutable and cheap to make at every point
    """One communication point after the exchange and before the step; read-only views
    that are overwritten at the next point (copy what you keep).

    Attributes:
        k: communication point index; t: its time t0 + k h [s].
        y: (m, 3) true positions [m]; y_measured: (m, 3) what the base station measured
            (after every manipulator) [m]; xi: (m, 3) controller inputs [m];
        u: (m, 3) acceleration commands [m/s²]; h: (m, 3) formation offsets [m];
        r: (tau, 3) target positions [m]; extra: (m, n_extra) the plant outputs named by
            :attr:`StartEvent.extras`.  Agents are ordered group by group.
    """

    k: int
    t: float
    y: NDArray[np.float64]
    y_measured: NDArray[np.float64]
    xi: NDArray[np.float64]
    u: NDArray[np.float64]
    h: NDArray[np.float64]
    r: NDArray[np.float64]
    extra: NDArray[np.float64]


@dataclass(frozen=True, slots=True, eq=False)
class BlockEvent:
    """Consecutive communication points ``k0 .. k0 + count - 1`` at once (C block path):
    the fields of :class:`StepEvent` with a leading point axis, read-only views
    overwritten by the next block.

    Attributes:
        k0: first point; count: number of points; t: (count,) times t0 + k h [s];
        y, y_measured, xi, u, h: (count, m, 3); r: (count, tau, 3); extra: (count, m, n_extra).
    """

    k0: int
    count: int
    t: NDArray[np.float64]
    y: NDArray[np.float64]
    y_measured: NDArray[np.float64]
    xi: NDArray[np.float64]
    u: NDArray[np.float64]
    h: NDArray[np.float64]
    r: NDArray[np.float64]
    extra: NDArray[np.float64]


class Observer(Protocol):
    """Watches an execution (the recorder, a progress line, a test probe)."""

    def on_start(self, event: StartEvent) -> None:
        """Once, after every slave is initialised and before the first point."""

    def on_step(self, event: StepEvent) -> None:
        """At every communication point, after the exchange.

        An observer may also define ``on_block(event: BlockEvent)``, which then replaces
        ``on_step``; when every observer has it, the C loop runs many points per call."""

    def on_end(self, status: RunStatus) -> None:
        """Once, after every slave is freed (also after a failure or Ctrl-C)."""


class Measurement(NamedTuple):
    """What a manipulator receives at a communication point.

    Attributes:
        k: communication point index; t: its time [s].
        true: (m, 3) the plants' true positions [m] (read-only).
        measured: (m, 3) the measurement so far [m] (read-only): the true positions for
            the first manipulator, the previous manipulator's output for the next.
        command: (m, 3) the acceleration command held over the last step [m/s²]
            (read-only; zeros at the first point), or None when not given.
        plant_outputs: (m, n) the plant outputs named by ``plant_output_names`` at this
            point (read-only): the union of every manipulator's ``plant_outputs``
            attribute (e.g. the IMU for an on-board estimator); None when none asks.
        plant_output_names: the column names of ``plant_outputs``.
    """

    k: int
    t: float
    true: NDArray[np.float64]
    measured: NDArray[np.float64]
    command: NDArray[np.float64] | None = None
    plant_outputs: NDArray[np.float64] | None = None
    plant_output_names: tuple[str, ...] = ()


class Manipulator(Protocol):
    """Changes what the base station measures (sensor noise, link delay, ...).

    Optional: a ``plant_outputs`` attribute (names of plant outputs it needs in
    :attr:`Measurement.plant_outputs`, read from every plant at every point) and a
    ``close()`` method, called once when the execution frees its slaves (e.g. to free the
    FMU instances of an on-board estimator).
    """

    def measure(self, point: Measurement) -> NDArray[np.float64]:
        """Return the (m, 3) positions the base station receives at ``point`` [m].

        The result may be an array the manipulator owns and overwrites at the next call;
        it must not be ``point.true`` modified in place.
        """
        ...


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


class WindSource(Protocol):
    """The air velocity at every agent (written to the plants' ``wind.x/y/z`` inputs)."""

    def velocity(self, k: int) -> NDArray[np.float64]:
        """(m, 3) wind at communication point ``k`` [m/s, ENU], held over the step."""
        ...


def _initialise(slave: Slave, params: Mapping[str, float], t0: float, t_end: float) -> None:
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


class Execution:
    """Instantiates every slave, then runs ``exchange -> observers -> advance`` per point.

    Args:
        structure: what to run.
        workdir: a folder for extracted FMUs and the compiled batch loop.
        algorithm: the master algorithm (default :class:`SequentialAlgorithm`).
        observers: called in order at start, at every point and at the end.
        manipulators: applied in order to the measured positions at every point.
        loop: force a step loop (``LoopPath.PYTHON``: the reference); None: the fastest
            one this run allows (:meth:`loop_path` says which and why).
        threads: threads stepping disjoint sets of FMU instances between exchanges (C
            paths only; bit-identical to one thread).  Refused (one thread, with the
            reason in :attr:`threads_reason`) on the Python path and when an FMU declares
            ``canBeInstantiatedOnlyOncePerProcess``; at most one per agent.
        wind: the air velocity written to every plant with its command (None: the plants'
            ``wind`` inputs keep their start value, still air).
        downlink: the command link: the plants get what it delivers instead of the
            controllers' output (None: every command arrives at once).
        failures: the run's agent failures (None: none; see ``_failures.py``): they switch
            the graph and replace failed agents' commands, on the Python path.
        links: decentralised mode: each agent's xi from its own (measured) position and
            its neighbours' messages over these links (None: the base station's
            xi = L_f y + b).

    Raises:
        ValueError: ``threads`` < 1.
    """

    def __init__(self, structure: SystemStructure, *, workdir: Path,
                 algorithm: Algorithm | None = None,
                 observers: Sequence[Observer] = (),
                 manipulators: Sequence[Manipulator] = (),
                 loop: LoopPath | None = None, threads: int = 1,
                 wind: WindSource | None = None, links: LinkNetwork | None = None,
                 failures: AgentFailures | None = None,
                 downlink: CommandDownlink | None = None) -> None:
        if not (isinstance(threads, int) and threads >= 1):
            raise ValueError(f"'threads' must be an integer >= 1 (got {threads!r})")
        self.structure = structure
        self.wind = wind
        self.downlink = downlink
        self.links = links
        self.failures = failures
        self._L_f, self._L_tau = structure.L_f, structure.L_tau  # the graph in force
        self.requested_threads = threads
        self._threads, self._threads_reason = 1, "one thread requested"
        self.requested_loop = LoopPath(loop) if loop is not None else None
        self._path, self._path_reason = LoopPath.PYTHON, "not started"
        self._native: NativeLoop | None = None
        self.algorithm = algorithm or SequentialAlgorithm()
        self.observers = tuple(observers)
        self.manipulators = tuple(manipulators)
        self.workdir = workdir
        m, tau = structure.m, len(structure.topology.targets)
        self._y, self._xi, self._u, self._h = (np.zeros((m, 3)) for _ in range(4))
        self._y_measured = self._y  # the same array unless a manipulator measures differently
        self._r = np.zeros((tau, 3))
        self._units: dict[Path, FmuUnit] = {}
        self._factory = SlaveFactory(workdir)  # in process, or in a worker process per FMU
        self._plants: list[Slave] = []
        self._controllers: list[Slave] = []
        self._batched = False
        self._wind_in: RealBatch | None = None
        self._sensor_out: RealBatch | None = None  # plant outputs manipulators ask for
        self._sensor_names: tuple[str, ...] = ()
        self._chunk_start, self._chunk_b = 0, np.zeros((0, m, 3))
        self._chunk_h, self._chunk_r = np.zeros((0, m, 3)), np.zeros((0, tau, 3))
        self._extras: tuple[str, ...] = ()
        self._extra = np.zeros((m, 0))
        self._k = 0
        self._loop_start: float | None = None
        self._loop_wall = 0.0
        self._views = tuple(_read_only(a) for a in (self._y, self._xi, self._u, self._h, self._r))

    @property
    def k(self) -> int:
        """The current communication point index."""
        return self._k

    @property
    def batched(self) -> bool:
        """Whether FMI calls go through the compiled batch loop (else a Python loop)."""
        return self._batched

    @property
    def loop_path(self) -> LoopPath:
        """The step loop that ran (or runs); see :class:`LoopPath`."""
        return self._path

    @property
    def loop_path_reason(self) -> str:
        """Why :attr:`loop_path` was chosen (e.g. ``manipulators run in Python``)."""
        return self._path_reason

    @property
    def threads(self) -> int:
        """Threads that step the FMU instances (1 unless the C loop runs with more)."""
        return self._threads

    @property
    def threads_reason(self) -> str:
        """Why :attr:`threads` is what it is (e.g. an FMU that forbids it)."""
        return self._threads_reason

    @property
    def extras(self) -> tuple[str, ...]:
        """Extra plant outputs recorded per agent (attitude, thrusts), once instantiated."""
        return self._extras

    @property
    def slaves(self) -> tuple[Slave, ...]:
        """Every instance once instantiated, in step order: controller then plant, per agent."""
        return tuple(x for pair in zip(self._controllers, self._plants) for x in pair)

    def fmu_hashes(self) -> dict[str, str]:
        """sha256 of every FMU file opened, by path."""
        return {str(unit.path): unit.sha256 for unit in self._units.values()}

    # ------------------------------------------------------------------ set-up
    def _unit(self, path: Path) -> FmuUnit:
        if path not in self._units:
            try:
                self._units[path] = FmuUnit.open(path, workdir=self.workdir)
            except (OSError, ValueError) as exc:  # unreadable, unsafe or not FMI 2.0 CS
                raise FmuError(path.name, "open FMU", None, str(exc)) from exc
        return self._units[path]

    def _plant_extras(self) -> tuple[str, ...]:
        """Attitude and thrust outputs, recorded when every plant has them."""
        extras: tuple[str, ...] = ()
        for group in (ATTITUDE_OUTPUTS, THRUST_OUTPUTS):
            if all(all(a.plant.variable_name(p) in self._unit(a.plant.path).value_references
                       for p in group) for a in self.structure.agents):
                extras += group
        return extras

    def instantiate(self) -> None:
        """Start every slave, then group each phase's calls into one batch."""
        s = self.structure
        t_end = s.time(s.n_steps)
        self._extras = self._plant_extras()
        plants, controllers = self._plants, self._controllers  # filled as they start: freed on failure
        for spec in s.agents:
            for slaves, choice, role in ((plants, spec.plant, "plant"),
                                         (controllers, spec.controller, "controller")):
                slave = self._factory.make(self._unit(choice.path), choice, f"{spec.name}.{role}")
                slaves.append(slave)
                _initialise(slave, choice.parameters, s.t0, t_end)
        # the C loop cannot call into a worker process: then the Python (reference) path
        lib = (BatchLibrary(None, None) if self._factory.out_of_process
               else BatchLibrary.load())
        self._batched = lib.compiled
        self._plant_out = RealBatch(lib, RealCall.GET, plants,
                                    [p.block([*POSITION_OUTPUTS, *self._extras]) for p in plants])
        self._plant_in = RealBatch(lib, RealCall.SET, plants,
                                   [p.block(COMMAND_INPUTS) for p in plants])
        self._ctrl_in = RealBatch(lib, RealCall.SET, controllers,
                                  [c.block(CONTROLLER_INPUTS) for c in controllers])
        self._ctrl_out = RealBatch(lib, RealCall.GET, controllers,
                                   [c.block(CONTROLLER_OUTPUTS) for c in controllers])
        self._wind_in = (RealBatch(lib, RealCall.SET, plants, [p.block(WIND_INPUTS) for p in plants])
                         if self.wind is not None else None)
        self._sensor_names = tuple(dict.fromkeys(
            n for mp in self.manipulators for n in getattr(mp, "plant_outputs", ())))
        if self._sensor_names:
            self._sensor_out = RealBatch(lib, RealCall.GET, plants,
                                         [p.block(self._sensor_names) for p in plants])
        self._step = StepBatch(lib, self.slaves)
        self._motors_off = ({i: self._plants[i].block([MOTOR_INPUT])  # resolved before the run
                             for i in self.failures.motor_agents()} if self.failures else {})
        self._extra = _read_only(self._plant_out.values[:, 3:])  # its buffer is never reallocated
        stages = self._stages()
        self._path, self._path_reason = self._choose_path(lib, stages)
        if self._path is not LoopPath.PYTHON:
            self._threads, self._threads_reason = self._choose_threads()
            self._native = NativeLoop(
                lib, plant_out=self._plant_out, plant_in=self._plant_in, ctrl_in=self._ctrl_in,
                ctrl_out=self._ctrl_out, step=self._step, L_f=s.L_f, t0=s.t0, h=s.step,
                jacobi=self.algorithm.kind is AlgorithmKind.JACOBI, threads=self._threads,
                position_bound=s.scenario.simulation.position_bound,
                stages=[st for st in stages if st is not None])
        elif self.requested_threads > 1:
            self._threads_reason = f"the {self._path.value} path runs on one thread"

    def _choose_threads(self) -> tuple[int, str]:
        """Threads for the C loop: as requested, unless an FMU forbids sharing a process."""
        wanted = self.requested_threads
        if wanted == 1:
            return 1, "one thread requested"
        once = sorted(u.path.name for u in self._units.values()
                      if getattr(u.model_description.coSimulation,
                                 "canBeInstantiatedOnlyOncePerProcess", False))
        if once:
            return 1, f"refused: {', '.join(once)} declares canBeInstantiatedOnlyOncePerProcess"
        n = min(wanted, self.structure.m)
        return n, "requested" if n == wanted else f"requested {wanted}, one per agent at most"

    def _stages(self) -> list[NativeStage | None]:
        """Every manipulator as a C-loop stage (None: it runs in Python only)."""
        stage = "native_stage"
        return [getattr(x, stage)(self.structure.m) if callable(getattr(x, stage, None)) else None
                for x in self.manipulators]

    def _choose_path(self, lib: BatchLibrary,
                     stages: list[NativeStage | None]) -> tuple[LoopPath, str]:
        """The one place that decides which step loop runs, and why (``stages``: the
        manipulators' C-loop stages, :meth:`_stages`)."""
        if self.requested_loop is LoopPath.PYTHON:
            return LoopPath.PYTHON, "requested"
        if not all(callable_from_c(x) for x in self.slaves):
            return LoopPath.PYTHON, "an out-of-process FMU is called from Python"
        if lib.loop is None:
            return LoopPath.PYTHON, "no C compiler: the batch loop is not compiled"
        if self._sensor_names:
            return LoopPath.PYTHON, ("an on-board estimator (FMU per agent) is stepped by its "
                                     "manipulator in Python")
        python_only = [type(x).__name__ for x, st in zip(self.manipulators, stages)
                       if st is None]
        if python_only:
            return LoopPath.PYTHON, f"manipulator {python_only[0]} runs in Python"
        if self.wind is not None:
            return LoopPath.PYTHON, "the wind field runs in Python"
        if self.downlink is not None:
            return LoopPath.PYTHON, "the command link (radio.downlink) runs in Python"
        if self.links is not None:
            return LoopPath.PYTHON, "decentralised mode: the per-link messages run in Python"
        if self.failures is not None:
            return LoopPath.PYTHON, "agent failures switch the graph and the commands in Python"
        if type(self.algorithm) not in (SequentialAlgorithm, JacobiAlgorithm):
            return LoopPath.PYTHON, f"algorithm {type(self.algorithm).__name__} runs in Python"
        blocks = all(callable(getattr(o, "on_block", None)) for o in self.observers)
        if self.requested_loop is LoopPath.C_POINT or not blocks:
            return LoopPath.C_POINT, ("requested" if self.requested_loop is LoopPath.C_POINT
                                      else "an observer needs every point (no on_block)")
        return LoopPath.C_BLOCK, "every observer takes blocks"

    # ------------------------------------------------------------------ phases used by algorithms
    def read_plants(self) -> None:
        """y (and the extras: attitude, thrusts) from every plant, one batched call; then
        every manipulator in order makes the measured positions."""
        self._plant_out(self.structure.time(self._k))
        self._y[:] = self._plant_out.values[:, :3]
        guarded = self._y if self.failures is None else self.failures.guarded(self._k, self._y)
        check_positions(guarded, bound=self.structure.scenario.simulation.position_bound,
                        agents=self.structure.agents, plants=self._plants,
                        time=self.structure.time(self._k))
        self._y_measured = self._y
        if self.manipulators:
            self._measure()

    def _measure(self) -> None:
        k, t = self._k, self.structure.time(self._k)
        true, command = self._views[0], self._views[2]  # u still holds u_{k-1}
        if self.downlink is not None:
            command = self.downlink.applied  # what the agents applied over the last step
        sensors = None
        if self._sensor_out is not None:
            self._sensor_out(t)
            sensors = _read_only(self._sensor_out.values)
        measured = true
        for manipulator in self.manipulators:
            out = manipulator.measure(Measurement(k, t, true, measured, command, sensors,
                                                  self._sensor_names))
            if not (isinstance(out, np.ndarray) and out.shape == self._y.shape):
                raise TypeError(f"{type(manipulator).__name__}.measure must return an array of "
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
            raise FmuError(self._controllers[bad].name, "fmi2GetReal",
                           self.structure.time(self._k), _U_NOT_FINITE)

    def write_u(self) -> None:
        """u_i to every plant, one batched call (and the wind, when there is one); failed
        agents get their failure's command (and ``motors_off``); with a command link, what it
        delivers."""
        if self.failures is not None:
            self.failures.command(self._k, self._y, self._u)
        self._plant_in.values[:] = self._u if self.downlink is None else self.downlink.deliver(self._u)
        self._plant_in(self.structure.time(self._k))
        if self.failures is not None:
            for i in self.failures.stopping(self._k):
                self._motors_off[i].values[:] = 1.0
                self._plants[i].set_block(self._motors_off[i])
        if self._wind_in is not None:
            self._wind_in.values[:] = self.wind.velocity(self._k)
            self._wind_in(self.structure.time(self._k))

    def compute_xi(self, k: int) -> None:
        """xi = L_f (y - h) + L_tau r = L_f y + b_k, with b_k = L_tau r(t_k) - L_f h(t_k)
        precomputed for a chunk of steps (it does not depend on the plants); y is the
        measured position.  In decentralised mode each agent's own measured position and
        the messages its links deliver (:class:`~niswarm.orchestrator.master.LinkNetwork`)."""
        if self.failures is not None and self.failures.update_graph(k):
            self._L_f, self._L_tau = self.failures.L_f, self.failures.L_tau
            self._chunk_b = self._chunk_b[:0]  # b_k from the new graph on
        j = k - self._chunk_start
        if not 0 <= j < len(self._chunk_b):
            self._load_chunk(k)
            j = 0
        self._h[:] = self._chunk_h[j]
        self._r[:] = self._chunk_r[j]
        if self.links is not None:
            self.links.xi(k, self._y_measured, self._chunk_b[j], out=self._xi)
            return
        np.add(self._L_f @ self._y_measured, self._chunk_b[j], out=self._xi)

    def _load_chunk(self, k: int) -> None:
        s = self.structure
        end = min(k + _CHUNK, s.n_steps + 1)
        if self.failures is not None:  # a chunk never spans a change of the graph
            end = min(end, self.failures.next_switch(k))
        ks = np.arange(k, end)
        t = s.t0 + ks * s.step  # t_k = t0 + k h, from the integer counter
        self._chunk_h, self._chunk_r = s.signals.formation(t), s.signals.targets(t)
        self._chunk_b = _graph_offsets(self._L_f, self._L_tau, self._chunk_h, self._chunk_r)
        self._chunk_start = k

    def step_all(self, k: int) -> None:
        """Every controller and plant from t_k to t_k + h, one batched call."""
        self._step(self.structure.time(k), self.structure.step)
        self._factory.flush()  # out-of-process steps run in parallel: their replies, here

    # ------------------------------------------------------------------ run
    def _event(self, k: int) -> StepEvent:
        y, xi, u, h, r = self._views
        measured = y if self._y_measured is self._y else self._y_measured
        return StepEvent(k, self.structure.time(k), y, measured, xi, u, h, r, self._extra)

    def _run_python(self, n: int) -> None:
        """The reference loop: the algorithm's phases, observers, then every doStep."""
        for k in range(n + 1):
            self._k = k
            self.algorithm.exchange(self, k)
            if self.observers:
                event = self._event(k)
                for obs in self.observers:
                    obs.on_step(event)
            if k < n:
                self.algorithm.advance(self, k)

    def _run_native(self, n: int) -> None:
        """The C loop: points in calls of ``size`` (1 on :attr:`LoopPath.C_POINT`), never
        across a chunk of precomputed b_k; observers after each call."""
        m = self.structure.m
        size = 1 if self._path is LoopPath.C_POINT else max(1, min(_CHUNK, _BLOCK_AGENT_POINTS // m))
        out = np.zeros((size, m, self._plant_out.k))
        xi, u, meas = np.zeros((size, m, 3)), np.zeros((size, m, 3)), np.zeros((size, m, 3))
        k = 0
        while k <= n:
            self._k = k
            j = k - self._chunk_start
            if not 0 <= j < len(self._chunk_b):
                self._load_chunk(k)
                j = 0
            count = min(size, n + 1 - k, len(self._chunk_b) - j)
            done, failure = self._native.run(k, count, self._chunk_b[j:], out, xi, u, meas)
            if done:
                self._deliver(k, done, j, out, xi, u, meas if self.manipulators else None)
                self._k = k + done - 1
            k += done
            if failure is not None and failure.phase is LoopPhase.Y_CHECK:
                self._reference_point(k)  # the guard of the reference path decides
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
        self._y_measured = _read_only(self._native.last_meas) if self.manipulators else self._y
        self.algorithm.exchange(self, k)
        last[:] = self._plant_out.values  # for the C loop's next point
        self._native.last_meas[:] = self._y_measured
        if self._path is LoopPath.C_POINT:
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
        if self._path is LoopPath.C_POINT:
            self._plant_out.values[:] = out[0]
            self._y[:], self._xi[:], self._u[:] = out[0, :, :3], xi[0], u[0]
            self._h[:], self._r[:] = self._chunk_h[j], self._chunk_r[j]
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
            raise FmuError(self._controllers[i].name, "fmi2GetReal", t, _U_NOT_FINITE)
        else:
            slaves, call = {LoopPhase.GET_Y: (self._plants, "fmi2GetReal"),
                            LoopPhase.SET_XI: (self._controllers, "fmi2SetReal"),
                            LoopPhase.GET_U: (self._controllers, "fmi2GetReal"),
                            LoopPhase.SET_U: (self._plants, "fmi2SetReal")}[failure.phase]
            slaves[i].time = t
            slaves[i].check(call, status)
        raise FmuError("C loop", failure.phase.name, t, f"status {status}")  # check() raised

    def run(self) -> RunStatus:
        """Run to the end; never raises for FMU errors or Ctrl-C (see the status)."""
        status = RunStatus(StatusKind.COMPLETED, steps_completed=0)
        n = self.structure.n_steps
        try:
            self.instantiate()
            start = StartEvent(self.structure, self._extras)
            self._loop_start = time.perf_counter()
            for obs in self.observers:
                obs.on_start(start)
            if self._native is None:
                self._run_python(n)
            else:
                self._run_native(n)
            detail = self.failures.status_detail(n) if self.failures is not None else ""
            status = RunStatus(StatusKind.COMPLETED, detail, steps_completed=n)
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM inside terminate_as_interrupt
            status = RunStatus(StatusKind.INTERRUPTED, f"{interrupt_reason(exc)} at t = "
                               f"{self.structure.time(self._k):.6g} s", self._k)
        except FmuError as exc:
            status = RunStatus(StatusKind.FAILED, str(exc), self._k)
        except Exception as exc:  # an observer, a manipulator, memory: still save what we have
            status = RunStatus(StatusKind.FAILED, f"{type(exc).__name__} at t = "
                               f"{self.structure.time(self._k):.6g} s: {exc}", self._k)
        finally:
            if self._loop_start is not None:
                self._loop_wall = time.perf_counter() - self._loop_start
            self.free()
        for obs in self.observers:
            obs.on_end(status)
        return status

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
        for manipulator in self.manipulators:
            close = getattr(manipulator, "close", None)
            if callable(close):
                close()
        for slave in (*self._controllers, *self._plants):
            try:
                slave.terminate()
            except FmuError:
                pass  # the run's status already says what failed; free the instance anyway
            slave.free()
        self._factory.close()
