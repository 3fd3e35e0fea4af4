"""Agent failures during a run: an agent's motors stop or it lands; after a detection
delay the base station removes it from the graph and certifies the graph that remains.

:class:`AgentFailures` is the stage of a scenario's ``[[failures]]``: a COMMAND stage with
timed actions (``_stage.py``):

- :meth:`~AgentFailures.command` (every point): from the failure point on, a failed
  agent's command is replaced: ``motor-stop`` writes 0 (the motors are off), ``land`` the
  on-board landing command (below).
- :meth:`~AgentFailures.act` at k_fail - 1: the agent's position is no longer checked
  against ``position_bound`` (a fallen agent keeps falling: there is no ground model);
  at k_fail: ``motors_off`` = 1 for ``motor-stop`` (and an ``AgentFailed`` event); at
  k_detect - 1, before ξ of the detection point: the failed agents' rows and columns leave
  ``L_f`` and ``L_tau`` (their edges to agents and targets; the neighbours' degrees drop
  with them), the remaining graph is certified (Assumptions 1-3 per group, the sampled
  loop's spectral radius, η) and recorded (a ``GraphChanged`` event when η changes).  Until
  then the base station uses the failed agent's (true, wrong) position.

Landing: the agent holds its horizontal position at the failure point and descends to
z = 0 (the ground) under a position-velocity cascade, v_d = sat(k_p (p_land - p), v_max),
u = k_v (v_d - v̂), k_p = 1 1/s, k_v = 4 1/s (a critically damped double pole at -2 rad/s
when not saturated), v_max the failure's ``landing_speed``; v̂ is the backward difference
of the agent's true position over one communication step (an on-board estimate).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from niswarm.models import (
    MOTOR_INPUT,
    Certificate,
    DirectedEdge,
    Pin,
    SingularLaplacianError,
    Topology,
    UndirectedEdge,
    certificate,
    formation_weights,
    laplacians,
)

from ..master import AgentFailed, CommandPoint, ExecutionControl, GraphChanged, Signal, SystemStructure
from ..results import MetricsContext, StageMetrics, failure_metrics
from ..scenario._certify import agent_models
from ..scenario._format import Failure, FailureMode, Scenario
from ..scenario._graph import scenario_controller

__all__ = ["LANDING_POSITION_GAIN", "LANDING_VELOCITY_GAIN", "AgentFailures", "FailureEvent",
           "certify_remaining", "planned_removals", "remaining_topology"]

LANDING_POSITION_GAIN = 1.0  # k_p [1/s]: desired descent velocity per metre to go
LANDING_VELOCITY_GAIN = 4.0  # k_v [1/s]: acceleration per m/s of velocity error


@dataclass(frozen=True, slots=True)
class FailureEvent:
    """One scheduled failure: agent ``index`` (structure order) fails at point ``k_fail``
    and is removed at point ``k_detect`` (> n_steps: never, the run ends first)."""

    agent: str
    index: int
    mode: FailureMode
    k_fail: int
    k_detect: int
    detection_delay: float
    landing_speed: float


def remaining_topology(topology: Topology, removed: set[str]) -> Topology | None:
    """``topology`` without the ``removed`` agents and every edge, link and pin that
    touches them; a group left empty is dropped.  None when no agent remains."""
    keep = tuple(a for a in topology.agents if a not in removed)
    if not keep:
        return None
    groups = [(name, tuple(a for a in members if a not in removed))
              for name, members in zip(topology.group_names, topology.groups)]
    groups = [(name, members) for name, members in groups if members]
    return Topology(
        agents=keep, groups=tuple(m for _, m in groups), group_names=tuple(n for n, _ in groups),
        targets=topology.targets,
        undirected=tuple(UndirectedEdge(e.a, e.b, e.weight) for e in topology.undirected
                         if e.a not in removed and e.b not in removed),
        directed=tuple(DirectedEdge(e.source, e.sink, e.weight) for e in topology.directed
                       if e.source not in removed and e.sink not in removed),
        pins=tuple(Pin(p.target, p.agent, p.gain) for p in topology.pins if p.agent not in removed))


def certify_remaining(scenario: Scenario, topology: Topology) -> Certificate:
    """The stability certificate of ``scenario`` flown by ``topology``'s agents only:
    Theorem 2's conditions, the sampled-data loop at the scenario's communication step
    (with its latency and the remaining agents' plant models, as ``certify``), η."""
    kept = set(topology.agents)
    groups = tuple(g.model_copy(update={"agents": tuple(a for a in g.agents if a in kept)})
                   for g in scenario.groups if any(a in kept for a in g.agents))
    remaining = scenario.model_copy(update={  # only read for the agents' plant models
        "agents": tuple(a for a in scenario.agents if a.name in kept), "groups": groups})
    return certificate(controller=scenario_controller(scenario), sigma=scenario.controller.sigma,
                       topology=topology, step=scenario.simulation.communication_step,
                       agents=agent_models(remaining),
                       delay_steps=scenario.measurement.delay_steps + scenario.radio.downlink.delay_steps)


def planned_removals(scenario: Scenario) -> list[tuple[float, tuple[str, ...], Topology | None]]:
    """What the base station will remove, in detection order: (detection time [s], every
    agent removed by then, the remaining topology or None when none remains), one entry
    per distinct detection time inside the run (what ``niswarm check`` certifies ahead)."""
    from ..scenario._graph import scenario_topology

    sim = scenario.simulation
    t_end = sim.start_time + sim.duration
    times = sorted({f.t + f.detection_delay for f in scenario.failures
                    if f.t + f.detection_delay <= t_end + 1e-9 * max(1.0, abs(t_end))})
    topology = scenario_topology(scenario)
    out = []
    for t in times:
        removed = {f.agent for f in scenario.failures if f.t + f.detection_delay <= t}
        out.append((t, tuple(sorted(removed)), remaining_topology(topology, removed)))
    return out


def _embedded(matrix: sp.csr_array, rows: NDArray[np.intp], cols: NDArray[np.intp] | None,
              shape: tuple[int, int]) -> sp.csr_array:
    """``matrix`` (of the remaining agents) placed at ``rows`` x ``cols`` of a zero matrix
    of ``shape`` (cols None: the columns as they are); CSR with sorted indices."""
    coo = matrix.tocoo()
    c = coo.col if cols is None else cols[coo.col]
    return sp.csr_array(sp.coo_array((coo.data, (rows[coo.row], c)), shape=shape).tocsr())


def _broken(cert: Certificate) -> list[dict[str, Any]]:
    return [{"assumption": r.assumption.value, "subject": r.subject, "message": r.message}
            for r in cert.assumptions.results if not r.ok]


class AgentFailures:
    """The failures of one run (see the module docstring).

    Args:
        structure: the run's system structure (agent order, graph, time grid).
        failures: the scenario's validated ``failures``.

    Attributes:
        L_f, L_tau: the graph the base station uses now (m x m, m x tau CSR).
        eta: (m, tau) the formation weights in force (rows of removed agents kept).
    """

    signal = Signal.COMMAND

    def __init__(self, structure: SystemStructure, failures: Sequence[Failure]) -> None:
        self.structure = structure
        index = {name: i for i, name in enumerate(structure.agent_names)}
        h, t0 = structure.step, structure.t0
        self.events = tuple(
            FailureEvent(f.agent, index[f.agent], f.mode, round((f.t - t0) / h),
                         round((f.t - t0) / h) + round(f.detection_delay / h), f.detection_delay,
                         f.landing_speed) for f in failures)
        self.L_f, self.L_tau = structure.L_f, structure.L_tau
        self.eta = np.array(structure.eta, dtype=float)
        self.records: dict[str, dict[str, Any]] = {}  # agent -> what its detection found
        self.eta_changes: list[tuple[int, NDArray[np.float64]]] = []  # (k, eta) from k on
        self._removed: set[str] = set()
        self._switches = sorted({e.k_detect for e in self.events if e.k_detect <= structure.n_steps})
        self._prev: NDArray[np.float64] | None = None
        self._land = np.zeros((structure.m, 3))
        self._lands = any(e.mode is FailureMode.LAND for e in self.events)

    # ------------------------------------------------------------------ the stage
    def command(self, point: CommandPoint) -> NDArray[np.float64]:
        """The commands with those of the agents failed at ``point.k`` replaced."""
        u = np.array(point.command)
        self.replace(point.k, point.true, u)
        return u

    def action_points(self) -> list[int]:
        """k_fail - 1 (unguard), k_fail (motors off, the event), k_detect - 1 (the graph)."""
        n = self.structure.n_steps
        points = {p for e in self.events for p in (e.k_fail - 1, e.k_fail)}
        points |= {k - 1 for k in self._switches}
        return sorted(p for p in points if -1 <= p <= n)

    def act(self, k: int, control: ExecutionControl) -> None:
        """The failures' timed actions at point ``k`` (see the module docstring)."""
        t = self.structure.time(k + 1)
        for e in self.events:
            if e.k_fail - 1 == k:
                control.unguard(e.index)
            if e.k_fail == k:
                control.notify(AgentFailed(k, self.structure.time(k), e.index))
                if e.mode is FailureMode.MOTOR_STOP:
                    control.set_plant_input(e.index, MOTOR_INPUT, 1.0)
        changes = len(self.eta_changes)
        if k + 1 <= self.structure.n_steps and self.update_graph(k + 1):
            control.set_graph(self.L_f, self.L_tau)
            if len(self.eta_changes) > changes:
                control.notify(GraphChanged(k + 1, t, self.eta.copy()))

    def run_info(self) -> dict[str, Any]:
        """``run.json``'s ``failures``."""
        return {"failures": self.summary()}

    def metrics(self, context: MetricsContext) -> StageMetrics:
        """``failures``: each failure's entry with when it reached the ground."""
        return StageMetrics("failures", failure_metrics(context.recording, self.summary()))

    # ------------------------------------------------------------------ hooks
    def next_switch(self, k: int) -> int:
        """The first detection point after ``k`` (n_steps + 1 when none): a chunk of
        precomputed b_k must end there."""
        return next((s for s in self._switches if s > k), self.structure.n_steps + 1)

    def update_graph(self, k: int) -> bool:
        """At a detection point: remove the agents detected at ``k``, certify the graph
        that remains and record it.  Returns whether the graph changed."""
        detected = [e for e in self.events if e.k_detect == k and e.agent not in self._removed]
        if not detected:
            return False
        self._removed |= {e.agent for e in detected}
        s = self.structure
        topology = remaining_topology(s.topology, self._removed)
        record = self._certify(topology)
        for e in detected:
            self.records[e.agent] = record
        if topology is None:  # nobody left: the base station sends nothing
            self.L_f = sp.csr_array((s.m, s.m))
            self.L_tau = sp.csr_array((s.m, len(s.topology.targets)))
            return True
        rows = np.array([s.agent_names.index(a) for a in topology.agents], dtype=np.intp)
        lap = laplacians(topology)
        self.L_f = _embedded(lap.L_f, rows, rows, (s.m, s.m))
        self.L_tau = _embedded(lap.L_tau, rows, None, (s.m, len(s.topology.targets)))
        try:
            eta = formation_weights(topology)
        except SingularLaplacianError:
            return True  # a group without a pin has no formation centre: keep the last one
        new = self.eta.copy()
        new[rows] = eta
        if not np.array_equal(new, self.eta):
            self.eta = new
            self.eta_changes.append((k, new.copy()))
        return True

    def _certify(self, topology: Topology | None) -> dict[str, Any]:
        s = self.structure
        out: dict[str, Any] = {"removed": sorted(self._removed),
                               "remaining": list(topology.agents) if topology else []}
        if topology is None:
            return out | {"ok": False, "assumptions_broken": [], "certificate": None,
                          "problems": ["no agent remains"]}
        try:
            cert = certify_remaining(s.scenario, topology)
        except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:  # the run goes on
            return out | {"ok": False, "assumptions_broken": [], "certificate": None,
                          "problems": [f"the certificate cannot be computed: {exc}"]}
        return out | {"ok": cert.ok, "assumptions_broken": _broken(cert),
                      "problems": list(cert.problems()),
                      "spectral_radius": cert.sampled.spectral_radius,
                      "certificate": cert.to_dict()}

    def replace(self, k: int, y: NDArray[np.float64], u: NDArray[np.float64]) -> None:
        """Replace, in place, the commands ``u`` (m, 3) of the agents failed at ``k``
        (``y``: the true positions (m, 3) at ``k``)."""
        if self._prev is None:
            self._prev = y.copy()
        h = self.structure.step
        for e in self.events:
            if k < e.k_fail:
                continue
            i = e.index
            if e.mode is FailureMode.MOTOR_STOP:
                u[i] = 0.0
                continue
            if k == e.k_fail:
                self._land[i] = (y[i, 0], y[i, 1], 0.0)
            velocity = (y[i] - self._prev[i]) / h
            wanted = LANDING_POSITION_GAIN * (self._land[i] - y[i])
            speed = float(np.linalg.norm(wanted))
            if speed > e.landing_speed:
                wanted *= e.landing_speed / speed
            u[i] = LANDING_VELOCITY_GAIN * (wanted - velocity)
        if self._lands:
            self._prev[:] = y

    def motor_agents(self) -> list[int]:
        """Agents (structure indices) whose motors stop at some point (``motor-stop``)."""
        return [e.index for e in self.events if e.mode is FailureMode.MOTOR_STOP]

    def stopping(self, k: int) -> list[int]:
        """Agents (structure indices) whose motors stop at point ``k``."""
        return [e.index for e in self.events if e.mode is FailureMode.MOTOR_STOP and e.k_fail == k]

    def guarded(self, k: int, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The positions the divergence guard checks at ``k``: failed agents' rows are 0."""
        failed = [e.index for e in self.events if k >= e.k_fail]
        if not failed:
            return y
        out = y.copy()
        out[failed] = 0.0
        return out

    # ------------------------------------------------------------------ results
    def failed_at(self) -> dict[str, float]:
        """Failure time [s] of every failing agent."""
        return {e.agent: self.structure.time(e.k_fail) for e in self.events}

    def summary(self) -> list[dict[str, Any]]:
        """One entry per failure (``run.json`` / ``metrics.json`` ``failures``): agent,
        mode, times, and what the certificate of the remaining graph found at its
        detection (``detected`` False when the run ended first)."""
        out = []
        for e in self.events:
            entry: dict[str, Any] = {
                "agent": e.agent, "mode": e.mode.value,
                "t_failure_s": self.structure.time(e.k_fail),
                "detection_delay_s": e.detection_delay,
                "t_detected_s": self.structure.time(e.k_detect),
                "detected": e.agent in self.records}
            if e.mode is FailureMode.LAND:
                entry["landing_speed_m_s"] = e.landing_speed
            record = self.records.get(e.agent)
            if record is not None:
                entry |= record
            out.append(entry)
        return out

    def status_detail(self, steps_completed: int) -> str:
        """The failures in one line, for a completed run's status."""
        parts = []
        for e in self.events:
            if e.k_fail > steps_completed:
                continue
            text = f"{e.agent} {e.mode.value} at t = {self.structure.time(e.k_fail):.6g} s"
            record = self.records.get(e.agent)
            if record is None:
                parts.append(f"{text}, not removed before the end")
                continue
            text += f", removed at t = {self.structure.time(e.k_detect):.6g} s"
            if record["ok"]:
                parts.append(f"{text} (remaining graph: every condition holds)")
            else:
                broken = sorted({f"Assumption {b['assumption']}" for b in record["assumptions_broken"]})
                what = ", ".join(broken) if broken else "; ".join(record["problems"])
                parts.append(f"{text} (remaining graph breaks {what})")
        return "; ".join(parts)
