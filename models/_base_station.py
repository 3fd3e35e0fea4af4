"""The base station as a model: xi = L_f (y - h(t)) + L_tau r(t), evaluated from time.

In niswarm's own master the base station is Python code; to run a whole swarm in another
FMI tool it must be an FMU.  :func:`base_station_model` builds it as a
:class:`~niswarm.models.StaticModel` (no state, direct feedthrough):

* inputs ``<agent>.pos.x|y|z`` [m] (the plants' positions), agents in topology order;
* outputs ``<agent>.xi.x|y|z`` [m] (the controllers' inputs), then the current targets
  ``<target>.r.x|y|z`` [m] and formation offsets ``<agent>.h.x|y|z`` [m] (for plots);
* parameters: every weight and gain of the graph (``weight.<a>.<b>`` of an undirected
  edge, ``link.<source>.<sink>`` of a directed one, ``gain.<target>.<agent>`` of a pin)
  and every signal parameter (see each signal record's ``parameters``).

``L_f`` and ``L_tau`` are assembled from the weight parameters exactly as
:func:`~niswarm.models.laplacians` assembles them from the topology, so ``xi_i`` depends on
the positions of agent i and of the agents it listens to only: the FMU's output
dependencies are the graph's sparsity.  The targets and formations are evaluated at the
FMU's current time (the communication point's time), with the same formulas as the
scenario's signals: static, static-then-velocity (a ramp from ``t_start``), a clamped C²
cubic spline through waypoints (held at its end points), a circle, a Lissajous curve;
circle, constant and piecewise-constant formations.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca

from ._graph import Topology, group_indices
from ._spec import StaticModel, Variable

__all__ = [
    "BASE_STATION_NAME",
    "FormationCircle",
    "FormationConstant",
    "FormationPath",
    "FormationPiecewise",
    "TargetCircle",
    "TargetLissajous",
    "TargetPath",
    "TargetRamp",
    "TargetStatic",
    "TargetWaypoints",
    "base_station_model",
]

BASE_STATION_NAME = "base_station"
_AXES = ("x", "y", "z")
Vec3 = tuple[float, float, float]


def _vec_vars(prefix: str, value: Sequence[float], unit: str, what: str) -> list[Variable]:
    return [Variable(f"{prefix}.{a}", unit, float(v), f"{what} {a}") for a, v in zip(_AXES, value)]


class _Params:
    """Makes one scalar symbol per parameter while collecting their Variables."""

    def __init__(self) -> None:
        self.symbols: list[ca.SX] = []
        self.variables: list[Variable] = []

    def take(self, variables: Sequence[Variable]) -> ca.SX:
        syms = [ca.SX.sym(v.name) for v in variables]
        self.symbols += syms
        self.variables += variables
        return ca.vertcat(*syms)

    def vector(self) -> ca.SX:
        return ca.vertcat(*self.symbols)


# ------------------------------------------------------------------------- targets
@dataclass(frozen=True, slots=True)
class TargetStatic:
    """r(t) = position [m]."""

    position: Vec3

    def expression(self, name: str, t: ca.SX, par: _Params) -> ca.SX:
        return par.take(_vec_vars(f"{name}.position", self.position, "m", "position"))


@dataclass(frozen=True, slots=True)
class TargetRamp:
    """r(t) = position + max(t - t_start, 0) velocity [m] (static, then constant velocity)."""

    position: Vec3
    velocity: Vec3
    t_start: float

    def expression(self, name: str, t: ca.SX, par: _Params) -> ca.SX:
        p = par.take(_vec_vars(f"{name}.position", self.position, "m", "position"))
        v = par.take(_vec_vars(f"{name}.velocity", self.velocity, "m/s", "velocity after t_start"))
        t0 = par.take([Variable(f"{name}.t_start", "s", float(self.t_start), "event time")])
        return p + ca.fmax(t - t0, 0.0) * v


@dataclass(frozen=True, slots=True)
class TargetWaypoints:
    """The C² cubic spline through ``positions`` at ``times`` with zero end velocity
    (scipy's ``CubicSpline(bc_type="clamped")``), held at its first/last waypoint outside
    [times[0], times[-1]].  The spline is solved inside the FMU from the waypoint parameters."""

    times: tuple[float, ...]
    positions: tuple[Vec3, ...]

    def expression(self, name: str, t: ca.SX, par: _Params) -> ca.SX:
        n = len(self.times)
        tk = par.take([Variable(f"{name}.waypoint[{i + 1}].t", "s", float(ti), "waypoint time")
                       for i, ti in enumerate(self.times)])
        yk = ca.horzcat(*[par.take(_vec_vars(f"{name}.waypoint[{i + 1}].position", pos, "m",
                                             "waypoint position"))
                          for i, pos in enumerate(self.positions)]).T  # (n, 3)
        hk = [tk[i + 1] - tk[i] for i in range(n - 1)]
        delta = [(yk[i + 1, :] - yk[i, :]) / hk[i] for i in range(n - 1)]
        # Slopes s_i: s_0 = s_{n-1} = 0; interior rows of the C² conditions.
        mat = ca.SX.zeros(n, n)
        rhs = ca.SX.zeros(n, 3)
        mat[0, 0] = 1.0
        mat[n - 1, n - 1] = 1.0
        for i in range(1, n - 1):
            mat[i, i - 1] = hk[i]
            mat[i, i] = 2.0 * (hk[i - 1] + hk[i])
            mat[i, i + 1] = hk[i - 1]
            rhs[i, :] = 3.0 * (hk[i] * delta[i - 1] + hk[i - 1] * delta[i])
        slopes = ca.solve(mat, rhs) if n > 2 else ca.SX.zeros(n, 3)
        tc = ca.fmin(ca.fmax(t, tk[0]), tk[n - 1])
        value = None
        for i in range(n - 1):
            s = (tc - tk[i]) / hk[i]
            h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
            h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
            seg = (h00 * yk[i, :] + h10 * hk[i] * slopes[i, :] + h01 * yk[i + 1, :]
                   + h11 * hk[i] * slopes[i + 1, :]).T
            value = seg if value is None else ca.if_else(tc >= tk[i], seg, value)
        return value


@dataclass(frozen=True, slots=True)
class TargetCircle:
    """r(t) = centre + radius (cos a, sin a, 0), a = angular_rate t + phase."""

    centre: Vec3
    radius: float
    angular_rate: float
    phase: float

    def expression(self, name: str, t: ca.SX, par: _Params) -> ca.SX:
        c = par.take(_vec_vars(f"{name}.centre", self.centre, "m", "centre"))
        rad, w, ph = (par.take([Variable(f"{name}.{key}", unit, float(v), key)])
                      for key, unit, v in (("radius", "m", self.radius),
                                           ("angular_rate", "rad/s", self.angular_rate),
                                           ("phase", "rad", self.phase)))
        a = w * t + ph
        return c + rad * ca.vertcat(ca.cos(a), ca.sin(a), 0.0)


@dataclass(frozen=True, slots=True)
class TargetLissajous:
    """r(t) = centre + amplitude * sin(frequency t + phase), per axis."""

    centre: Vec3
    amplitude: Vec3
    frequency: Vec3
    phase: Vec3

    def expression(self, name: str, t: ca.SX, par: _Params) -> ca.SX:
        c = par.take(_vec_vars(f"{name}.centre", self.centre, "m", "centre"))
        amp = par.take(_vec_vars(f"{name}.amplitude", self.amplitude, "m", "amplitude"))
        w = par.take(_vec_vars(f"{name}.frequency", self.frequency, "rad/s", "frequency"))
        ph = par.take(_vec_vars(f"{name}.phase", self.phase, "rad", "phase"))
        return c + amp * ca.sin(t * w + ph)


TargetPath = TargetStatic | TargetRamp | TargetWaypoints | TargetCircle | TargetLissajous


# ------------------------------------------------------------------------- formations
@dataclass(frozen=True, slots=True)
class FormationCircle:
    """h_i(t) = (radius cos a_i, radius sin a_i, z), a_i = angular_rate t + phase_i."""

    radius: float
    angular_rate: float
    phases: tuple[float, ...]
    z: float

    def expressions(self, group: str, agents: Sequence[str], t: ca.SX,
                    par: _Params) -> list[ca.SX]:
        rad, w, z = (par.take([Variable(f"{group}.{key}", unit, float(v), f"formation {key}")])
                     for key, unit, v in (("radius", "m", self.radius),
                                          ("angular_rate", "rad/s", self.angular_rate),
                                          ("z", "m", self.z)))
        out = []
        for agent, phase in zip(agents, self.phases):
            ph = par.take([Variable(f"{agent}.phase", "rad", float(phase), "formation phase")])
            a = w * t + ph
            out.append(ca.vertcat(rad * ca.cos(a), rad * ca.sin(a), z))
        return out


@dataclass(frozen=True, slots=True)
class FormationConstant:
    """h_i(t) = offsets[i] [m]."""

    offsets: tuple[Vec3, ...]

    def expressions(self, group: str, agents: Sequence[str], t: ca.SX,
                    par: _Params) -> list[ca.SX]:
        return [par.take(_vec_vars(f"{agent}.offset", off, "m", "formation offset"))
                for agent, off in zip(agents, self.offsets)]


@dataclass(frozen=True, slots=True)
class FormationPiecewise:
    """h_i(t) = offsets[s][i] for the last segment s with starts[s] <= t (the first
    segment before starts[0])."""

    starts: tuple[float, ...]
    offsets: tuple[tuple[Vec3, ...], ...]  # [segment][agent]

    def expressions(self, group: str, agents: Sequence[str], t: ca.SX,
                    par: _Params) -> list[ca.SX]:
        starts = [par.take([Variable(f"{group}.segment[{s + 1}].t_start", "s", float(v),
                                     "segment start")])
                  for s, v in enumerate(self.starts)]
        table = [[par.take(_vec_vars(f"{agent}.segment[{s + 1}].offset", off, "m",
                                     "formation offset"))
                  for agent, off in zip(agents, seg)] for s, seg in enumerate(self.offsets)]
        out = []
        for i in range(len(agents)):
            value = table[0][i]
            for s in range(1, len(starts)):
                value = ca.if_else(t >= starts[s], table[s][i], value)
            out.append(value)
        return out


FormationPath = FormationCircle | FormationConstant | FormationPiecewise


# ------------------------------------------------------------------------- the model
def _graph_parameters(topology: Topology, par: _Params) -> tuple[list, list, list]:
    undirected = [par.take([Variable(f"weight.{e.a}.{e.b}", "1", float(e.weight),
                                     f"edge weight a_ij between {e.a} and {e.b}")])
                  for e in topology.undirected]
    directed = [par.take([Variable(f"link.{e.source}.{e.sink}", "1", float(e.weight),
                                   f"link weight: {e.sink} listens to {e.source}")])
                for e in topology.directed]
    pins = [par.take([Variable(f"gain.{p.target}.{p.agent}", "1", float(p.gain),
                               f"pinning gain: {p.agent} listens to {p.target}")])
            for p in topology.pins]
    return undirected, directed, pins


def base_station_model(topology: Topology, targets: Sequence[TargetPath],
                       formations: Sequence[FormationPath], *,
                       name: str = BASE_STATION_NAME) -> StaticModel:
    """The base-station model of a topology (see the module docstring).

    Args:
        topology: agents (the order of the ports), groups, targets and every edge.
        targets: one path per ``topology.targets``, in order.
        formations: one formation per ``topology.group_names``, in order, each with one
            entry per agent of its group.

    Returns:
        A :class:`StaticModel` with 3m inputs, 3m + 3tau + 3m outputs.

    Raises:
        ValueError: when the numbers of targets, formations or formation entries do not
            match the topology.
    """
    if len(targets) != len(topology.targets):
        raise ValueError(f"'targets' must have {len(topology.targets)} entries (got {len(targets)})")
    groups = group_indices(topology)
    if len(formations) != len(groups):
        raise ValueError(f"'formations' must have {len(groups)} entries (got {len(formations)})")
    agents = topology.agents
    m = len(agents)
    t, y = ca.SX.sym("t"), ca.SX.sym("y", 3 * m)
    par = _Params()
    w_und, w_dir, gains = _graph_parameters(topology, par)
    r = [tr.expression(tn, t, par) for tn, tr in zip(topology.targets, targets)]
    h: list[ca.SX] = [ca.SX.zeros(3)] * m
    for gi, ix in enumerate(groups):
        exprs = formations[gi].expressions(topology.group_names[gi],
                                           [agents[i] for i in ix], t, par)
        for i, e in zip(ix, exprs):
            h[int(i)] = e
    idx, tidx = topology.agent_index(), topology.target_index()
    e = [y[3 * i:3 * i + 3] - h[i] for i in range(m)]  # y_i - h_i
    xi: list[ca.SX] = [ca.SX.zeros(3) for _ in range(m)]
    for edge, w in zip(topology.undirected, w_und):  # (D - A) from the edges
        i, j = idx[edge.a], idx[edge.b]
        xi[i] += w * (e[i] - e[j])
        xi[j] += w * (e[j] - e[i])
    for edge, w in zip(topology.directed, w_dir):
        i, j = idx[edge.sink], idx[edge.source]
        xi[i] += w * (e[i] - e[j])
    for pin, g in zip(topology.pins, gains):  # diag(g) e_i + L_tau r
        i = idx[pin.agent]
        xi[i] += g * (e[i] - r[tidx[pin.target]])
    outputs = ([Variable(f"{a}.xi.{ax}", "m", 0.0, f"controller input xi of {a}, axis {ax}")
                for a in agents for ax in _AXES]
               + [Variable(f"{tn}.r.{ax}", "m", 0.0, f"target {tn} position, axis {ax}")
                  for tn in topology.targets for ax in _AXES]
               + [Variable(f"{a}.h.{ax}", "m", 0.0, f"formation offset h of {a}, axis {ax}")
                  for a in agents for ax in _AXES])
    inputs = tuple(Variable(f"{a}.pos.{ax}", "m", 0.0, f"measured position of {a}, axis {ax}")
                   for a in agents for ax in _AXES)
    out = ca.vertcat(*xi, *r, *h)
    return StaticModel(
        name=name,
        description=(f"niswarm base station of {m} agents and {len(r)} targets: "
                     "xi = L_f (y - h(t)) + L_tau r(t) at the FMU's current time. Direct "
                     "feedthrough from every agent's position to its own xi and to the xi of "
                     "every agent that listens to it. A master that writes the positions and "
                     "reads xi at the same communication point (niswarm sequential; a "
                     "container transferring plant -> base station -> controller -> plant in "
                     "order) gives the paper's base station; a Jacobi master (every output "
                     "read before any input is written: libcosim, fmpy.ssp) adds one "
                     "communication step of delay here and one at the controller's "
                     "feedthrough."),
        inputs=inputs, outputs=tuple(outputs), parameters=tuple(par.variables),
        output=ca.Function("output", [t, y, par.vector()], [out], ["t", "u", "p"], ["y"]),
        extra={"role": "base_station", "agents": " ".join(agents),
               "targets": " ".join(topology.targets)})
