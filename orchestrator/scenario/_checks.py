"""Cross-field checks of a schema-valid scenario: names, sizes, time grid, theory.

Each check yields ``(field path, message)`` pairs; the loader attaches file and line.
The theory checks (SNI controller, Assumptions 1-3) run only once the names are
consistent, because they need the graph built from those names.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel

from niswarm.models import (
    CRAZYFLIE_TICK,
    CrazyflieParams,
    CrazyflieParamsError,
    ImuKalmanPrediction,
    PlantKind,
    TheoryMemo,
    plant_parameter_problems,
    plant_spec,
)

from ._failure_checks import failure_problems
from ._format import (
    CONTACT_DEPTH,
    CircleFormation,
    CircleTrajectory,
    CommunicationMode,
    ConstantFormation,
    ControllerStart,
    Downlink,
    EstimatorKind,
    LinkRadio,
    LissajousTrajectory,
    LossModel,
    PiecewiseFormation,
    Radio,
    Scenario,
    StaticThenVelocityTrajectory,
    Turbulence,
    WaypointsTrajectory,
)
from ._graph import scenario_realisation
from ._grid import GRID_TOL, whole_steps
from ._lps_checks import lps_problems
from ._step_checks import integration_step_problems
from ._theory import assumption_problems, controller_problems
from ._third_party import third_party_problems

__all__ = ["Findings", "semantic_problems", "whole_steps", "MAX_STEPS", "MAX_SUBSTEPS", "MAX_TIME",
           "MAX_WIND_SPEED", "TURBULENCE_STEPS_MIN"]

Found = Iterator[tuple[str, str]]
_GRID_TOL = GRID_TOL

MAX_STEPS = 10**9
"""Most communication steps a run may have."""
MAX_SUBSTEPS = 10**6
"""Most integration steps per communication step (communication / integration step)."""
MAX_TIME = 1e9
"""Largest |time| [s] of the run's grid (start_time + duration): beyond it, t0 + k h no
longer resolves the step of any sensible run (1e9 s is about 32 years)."""


def _duplicates(kind: str, section: str, names: list[str]) -> Found:
    first: dict[str, int] = {}
    for k, name in enumerate(names):
        if name in first:
            yield f"{section}[{k}].name", f"duplicate {kind} {name!r} (first at {section}[{first[name]}])"
        else:
            first[name] = k


def _names(sc: Scenario) -> Found:
    yield from _duplicates("agent", "agents", [a.name for a in sc.agents])
    yield from _duplicates("group", "groups", [g.name for g in sc.groups])
    yield from _duplicates("target", "targets", [t.name for t in sc.targets])


def _membership(sc: Scenario) -> Found:
    agents = {a.name for a in sc.agents}
    owner: dict[str, str] = {}
    for gi, group in enumerate(sc.groups):
        for ai, name in enumerate(group.agents):
            where = f"groups[{gi}].agents[{ai}]"
            if name not in agents:
                yield where, f"unknown agent {name!r}"
            elif name in owner:
                yield where, f"agent {name!r} is already in group {owner[name]!r}"
            else:
                owner[name] = group.name
    for k, agent in enumerate(sc.agents):
        if agent.name not in owner:
            yield f"agents[{k}]", f"agent {agent.name!r} belongs to no group"


def _unknown_agent(name: str, agents: set[str]) -> str:
    if name in agents:
        return f"agent {name!r} is in no group (list it in a group's 'agents')"
    return f"unknown agent {name!r}"


def _formation_sizes(sc: Scenario) -> Found:
    for gi, group in enumerate(sc.groups):
        size, f, base = len(group.agents), group.formation, f"groups[{gi}].formation"
        if isinstance(f, CircleFormation) and len(f.phases) != size:
            yield f"{base}.phases", f"needs one phase per agent of group {group.name!r}: {size} (got {len(f.phases)})"
        if isinstance(f, CircleFormation) and isinstance(f.radius, tuple) and len(f.radius) != size:
            yield (f"{base}.radius", f"needs one radius per agent of group {group.name!r} (or one "
                   f"for the group): {size} (got {len(f.radius)})")
        elif isinstance(f, ConstantFormation) and len(f.offsets) != size:
            yield f"{base}.offsets", (f"needs one offset per agent of group {group.name!r}: {size} (got "
                                      f"{len(f.offsets)})")
        elif isinstance(f, PiecewiseFormation):
            for si, seg in enumerate(f.segments):
                if len(seg.offsets) != size:
                    yield (f"{base}.segments[{si}].offsets",
                           f"needs one offset per agent of group {group.name!r}: {size} (got {len(seg.offsets)})")
                if si and seg.t_start <= f.segments[si - 1].t_start:
                    yield f"{base}.segments[{si}].t_start", "segment start times must increase"


def _graph_names(sc: Scenario) -> Found:
    group_of = {name: g.name for g in sc.groups for name in g.agents}
    # agents only sharpens a message ("in no group"): the check runs without that section
    agents = {a.name for a in getattr(sc, "agents", None) or ()}
    yield from _edges(sc, group_of, agents)
    yield from _links(sc, group_of, agents)
    yield from _pins(sc, group_of, agents)


def _edges(sc: Scenario, group_of: dict[str, str], agents: set[str]) -> Found:
    seen: dict[frozenset[str], int] = {}
    for k, edge in enumerate(sc.graph.edges):
        a, b = edge.between
        where = f"graph.edges[{k}]"
        unknown = [n for n in (a, b) if n not in group_of]
        for name in unknown:
            yield f"{where}.between", _unknown_agent(name, agents)
        if unknown:
            continue
        if a == b:
            yield f"{where}.between", f"self-loop on {a!r}"
        elif group_of[a] != group_of[b]:
            yield (f"{where}.between", f"{a!r} (group {group_of[a]!r}) and {b!r} (group {group_of[b]!r}) "
                   "are in different groups: use graph.links for edges between groups")
        key = frozenset((a, b))
        if key in seen:
            yield f"{where}.between", f"duplicate edge (first at graph.edges[{seen[key]}])"
        seen.setdefault(key, k)


def _links(sc: Scenario, group_of: dict[str, str], agents: set[str]) -> Found:
    seen: dict[tuple[str, str], int] = {}
    for k, link in enumerate(sc.graph.links):
        where = f"graph.links[{k}]"
        bad = False
        for field, name in (("source", link.source), ("sink", link.sink)):
            if name not in group_of:
                bad = True
                yield f"{where}.{field}", _unknown_agent(name, agents)
        if not bad and group_of[link.source] == group_of[link.sink]:
            yield where, (f"{link.source!r} and {link.sink!r} are both in group {group_of[link.sink]!r}: "
                          "use graph.edges inside a group")
        key = (link.source, link.sink)
        if key in seen:
            yield where, (f"duplicate link {link.source!r} -> {link.sink!r} "
                          f"(first at graph.links[{seen[key]}])")
        seen.setdefault(key, k)


def _pins(sc: Scenario, group_of: dict[str, str], agents: set[str]) -> Found:
    targets = {t.name for t in sc.targets}
    seen: dict[tuple[str, str], int] = {}
    for k, pin in enumerate(sc.graph.pins):
        if pin.target not in targets:
            yield f"graph.pins[{k}].target", f"unknown target {pin.target!r}"
        if pin.agent not in group_of:
            yield f"graph.pins[{k}].agent", _unknown_agent(pin.agent, agents)
        key = (pin.target, pin.agent)
        if key in seen:
            yield f"graph.pins[{k}]", (f"duplicate pin {pin.target!r} -> {pin.agent!r} "
                                       f"(first at graph.pins[{seen[key]}])")
        seen.setdefault(key, k)


def _waypoints(sc: Scenario) -> Found:
    for k, target in enumerate(sc.targets):
        tr = target.trajectory
        if isinstance(tr, WaypointsTrajectory):
            base = f"targets[{k}].trajectory"
            if len(tr.times) != len(tr.positions):
                yield f"{base}.positions", f"needs one position per time: {len(tr.times)} (got {len(tr.positions)})"
            if any(b <= a for a, b in zip(tr.times, tr.times[1:])):
                yield f"{base}.times", "must be strictly increasing"


def _event_times(sc: Scenario) -> Iterator[tuple[str, float]]:
    for k, target in enumerate(sc.targets):
        tr = target.trajectory
        if isinstance(tr, StaticThenVelocityTrajectory):
            yield f"targets[{k}].trajectory.t_start", tr.t_start
        elif isinstance(tr, (CircleTrajectory, LissajousTrajectory)) and tr.t_start is not None:
            yield f"targets[{k}].trajectory.t_start", tr.t_start
        elif isinstance(tr, WaypointsTrajectory):
            yield f"targets[{k}].trajectory.times[0]", tr.times[0]
            yield f"targets[{k}].trajectory.times[{len(tr.times) - 1}]", tr.times[-1]
    for gi, group in enumerate(sc.groups):
        f = group.formation
        if isinstance(f, PiecewiseFormation):
            for si, seg in enumerate(f.segments):
                yield f"groups[{gi}].formation.segments[{si}].t_start", seg.t_start


def _time_limits(sc: Scenario) -> Found:
    """Grid sizes a run can hold: step count, sub-steps per step, largest time."""
    sim = sc.simulation
    h = sim.communication_step
    steps = sim.duration / h
    if steps > MAX_STEPS:
        count = f"{steps:.6g}" if math.isfinite(steps) else "too many"
        yield ("simulation.duration", f"needs {count} communication steps of {h:g} s: "
               f"a run has at most {MAX_STEPS:.0e} (raise communication_step or shorten it)")
    if h / sim.integration_step > MAX_SUBSTEPS:
        yield ("simulation.integration_step",
               f"gives {h / sim.integration_step:.6g} integration steps per communication "
               f"step: at most {MAX_SUBSTEPS:.0e} (got {sim.integration_step:g} s)")
    end = abs(sim.start_time) + sim.duration
    if not end <= MAX_TIME:
        yield ("simulation.start_time" if abs(sim.start_time) > MAX_TIME / 2 else "simulation.duration",
               f"the run reaches |t| = {end:.6g} s: times beyond {MAX_TIME:.0e} s are refused "
               "(t0 + k h would no longer resolve the step)")


def _time_grid(sc: Scenario) -> Found:
    sim = sc.simulation
    h = sim.communication_step
    if any(True for _ in _time_limits(sc)):
        yield from _time_limits(sc)
        return
    n = whole_steps(sim.duration, h)
    if n is None:
        yield ("simulation.duration",
               f"must be a whole number of communication steps of {h} s (got {sim.duration} s = "
               f"{sim.duration / h:.6g} steps)")
    elif n == 0:
        yield ("simulation.duration", f"must be at least one communication step of {h} s "
               f"(got {sim.duration:g} s)")
    if sim.integration_step > h * (1 + _GRID_TOL):
        yield ("simulation.integration_step",
               f"must be <= communication_step {h} s (got {sim.integration_step} s)")
    for path, t in _event_times(sc):
        inside = sim.start_time < t < sim.start_time + sim.duration
        if inside and whole_steps(t - sim.start_time, h) is None:
            yield path, (f"event time {t} s must fall on a communication point "
                         f"(t0 + k*{h} s) or the tracking error is first order in the step")


def _fmu_paths(sc: Scenario, base_dir: Path) -> Found:
    """Every third-party FMU: the file exists, then its interface fits its role."""
    yield from third_party_problems(sc, base_dir)


def _controller_form(sc: Scenario) -> Found:
    c = sc.controller
    if (c.transfer_function is None) == (c.state_space is None):
        yield "controller", "give exactly one of 'transfer_function' or 'state_space'"
    if c.start is not ControllerStart.ZERO and c.fmu is not None:
        yield "controller.start", (f"a {c.start.value} start sets niswarm's controller state: "
                                   "it cannot be used with a third-party 'controller.fmu'")
    if c.initial_state and c.start is not ControllerStart.EXPLICIT:
        yield "controller.initial_state", "is used only with start = \"explicit\""


def _initial_state(sc: Scenario) -> Found:
    """Explicit controller states: known agents, n_c values per axis."""
    c = sc.controller
    if c.start is not ControllerStart.EXPLICIT:
        return
    agents = {a.name for a in sc.agents}
    try:
        n_c = scenario_realisation(sc).A.shape[0]
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        n_c = None  # the controller's own problem is reported by the theory checks
    for name, states in c.initial_state.items():
        where = f"controller.initial_state.{name}"
        if name not in agents:
            yield where, f"unknown agent {name!r}"
        for axis in "xyz":
            got = len(getattr(states, axis))
            if n_c is not None and got != n_c:
                yield (f"{where}.{axis}", f"needs one value per controller state: {n_c} "
                       f"(got {got})")


def _plant_parameters(sc: Scenario) -> Found:
    """Overrides must name parameters of the built-in plant model they apply to, with
    values that plant takes (its own rules: :func:`niswarm.models.plant_parameter_problems`)."""
    plants = [("plant", sc.plant)] + [(f"agents[{k}].plant", a.plant) for k, a in enumerate(sc.agents)
                                      if a.plant is not None]
    for where, plant in plants:
        if plant.fmu is not None:
            continue
        unknown = sorted(set(plant.parameters) - plant_spec(plant.model).parameter_names)
        for name in unknown:
            yield f"{where}.parameters", f"{plant.model.value} has no parameter {name!r}"
        for name, message in plant_parameter_problems(plant.model, plant.parameters):
            path = f"{where}.parameters" if name is None else f"{where}.parameters.{_key(name)}"
            yield path, f"{plant.model.value}: {message}"


def _key(name: str) -> str:
    """A parameter name as a path part (``init_pos.x`` is one TOML key: quoted)."""
    return f'"{name}"' if "." in name else name


def _crazyflie(sc: Scenario) -> Found:
    """A ``crazyflie`` plant: valid parameter values, the firmware's 1 ms tick as the
    integration step, communication steps of whole ticks."""
    plants = [("plant", sc.plant)] + [(f"agents[{k}].plant", a.plant) for k, a in enumerate(sc.agents)
                                      if a.plant is not None]
    used = False
    for where, plant in plants:
        if plant.fmu is not None or plant.model is not PlantKind.CRAZYFLIE:
            continue
        used = True
        known = plant_spec(plant.model).parameter_names
        try:
            CrazyflieParams().with_overrides(**{k: v for k, v in plant.parameters.items() if k in known})
        except CrazyflieParamsError as exc:
            yield f"{where}.parameters", str(exc)
    sim = sc.simulation
    if used and abs(sim.integration_step - CRAZYFLIE_TICK) > 1e-12:
        yield ("simulation.integration_step",
               f"must be {CRAZYFLIE_TICK:g} s with the 'crazyflie' plant (its firmware ticks at 1 kHz, "
               f"once per integration step; got {sim.integration_step:g} s)")
    elif used and whole_steps(sim.communication_step, CRAZYFLIE_TICK) is None:
        yield ("simulation.communication_step",
               f"must be a whole number of {CRAZYFLIE_TICK:g} s firmware ticks with the 'crazyflie' plant "
               f"(got {sim.communication_step:g} s)")


def _record_grid(sc: Scenario) -> Found:
    """record_every must divide the step count and every event step (metrics split there)."""
    every, sim = sc.outputs.record_every, sc.simulation
    if every == 1 or any(True for _ in _time_limits(sc)):
        return
    n = whole_steps(sim.duration, sim.communication_step)
    if n is not None and n % every:
        yield "outputs.record_every", f"must divide the {n} communication steps (got {every})"
    for path, t in _event_times(sc):
        k = whole_steps(t - sim.start_time, sim.communication_step)
        if k is not None and n is not None and 0 < k < n and k % every:
            yield "outputs.record_every", f"must divide the step of the event at {path} = {t} s (got {every})"


def _loss_fields(radio: Radio | LinkRadio | Downlink, where: str) -> Found:
    """Loss parameters must belong to the chosen loss model (a value the model ignores is a
    mistake), and a Gilbert-Elliott chain must be able to enter its bad state."""
    defaults = type(radio)()
    users = {"loss_probability": LossModel.BERNOULLI,
             **{f: LossModel.GILBERT_ELLIOTT for f in
                ("p_good_to_bad", "p_bad_to_good", "loss_good", "loss_bad")}}
    for field, model in users.items():
        if radio.loss is not model and getattr(radio, field) != getattr(defaults, field):
            yield f"{where}.{field}", (f"is used only by loss = '{model.value}' "
                                       f"(got loss = '{radio.loss.value}')")
    if radio.loss is LossModel.GILBERT_ELLIOTT and radio.p_good_to_bad == 0 and radio.loss_good == 0:
        yield f"{where}.p_good_to_bad", ("must be > 0 or no packet is ever lost "
                                         "(got 0 with loss_good = 0)")


def _radio(sc: Scenario) -> Found:
    """The base-station radio's loss parameters (see :func:`_loss_fields`), the position
    reports' and the commands' (``radio.downlink``)."""
    yield from _loss_fields(sc.radio, "radio")
    yield from _loss_fields(sc.radio.downlink, "radio.downlink")


MAX_WIND_SPEED = 150.0
"""Largest wind speed [m/s] (|wind.mean|, and each turbulence sigma): beyond any surface wind
ever measured (113 m/s, a gust on Barrow Island, 1996) and any drag model of a small drone."""
TURBULENCE_STEPS_MIN = 0.01
"""Shortest Dryden time constant L / V [communication steps]: faster gusts are white noise to
e^-100 between samples, and their exact discretisation (Van Loan) overflows."""


def _wind(sc: Scenario) -> Found:
    """Turbulence needs a positive sigma, positive length scales and a horizontal mean wind
    to carry it; a wind needs a plant with drag to act on; speeds within
    :data:`MAX_WIND_SPEED`; time constants L / V of at least
    :data:`TURBULENCE_STEPS_MIN` communication steps and at most :data:`MAX_TIME`."""
    wind = sc.wind
    dryden = wind.turbulence is Turbulence.DRYDEN
    speed = math.hypot(*wind.mean)
    if not speed <= MAX_WIND_SPEED:
        yield "wind.mean", (f"must be at most {MAX_WIND_SPEED:g} m/s in magnitude (got "
                            f"{speed:.6g} m/s: {list(wind.mean)})")
    if not dryden and any(wind.sigma):
        yield "wind.sigma", "is used only by turbulence = 'dryden' (got turbulence = 'none')"
    if dryden:
        yield from _turbulence(sc)
    if (dryden or any(wind.mean)) and not _any_drag(sc):
        yield "wind", ("acts through the plants' drag, which is 0 for every agent: set "
                       "plant.parameters.drag_xy / drag_z [1/s] (docs/realism.md)")


def _turbulence(sc: Scenario) -> Found:
    wind, h = sc.wind, sc.simulation.communication_step
    if any(s < 0 for s in wind.sigma) or not any(wind.sigma):
        yield "wind.sigma", f"must be >= 0 with at least one > 0 (got {list(wind.sigma)})"
    elif max(wind.sigma) > MAX_WIND_SPEED:
        yield "wind.sigma", f"must be at most {MAX_WIND_SPEED:g} m/s (got {list(wind.sigma)})"
    if any(L <= 0 for L in wind.length_scale):
        yield "wind.length_scale", f"must be > 0 (got {list(wind.length_scale)})"
    horizontal = math.hypot(wind.mean[0], wind.mean[1])
    if horizontal == 0:
        yield "wind.mean", ("needs a horizontal part: Dryden turbulence is carried past the "
                            f"vehicle at the mean wind speed (got {list(wind.mean)})")
    elif horizontal <= MAX_WIND_SPEED and all(L > 0 for L in wind.length_scale):
        for j, (sigma, L) in enumerate(zip(wind.sigma, wind.length_scale)):
            T = L / horizontal
            if sigma > 0 and not TURBULENCE_STEPS_MIN * h <= T <= MAX_TIME:
                yield f"wind.length_scale[{j}]", (
                    f"gives the time constant L / V = {T:.6g} s at the mean wind speed "
                    f"{horizontal:.6g} m/s: it must lie in [{TURBULENCE_STEPS_MIN:g} "
                    f"communication steps = {TURBULENCE_STEPS_MIN * h:.6g} s, {MAX_TIME:.0e} s] (got {L:g} m)")


def _rates(sc: Scenario) -> Found:
    """A rotating formation or target turns less than half a turn per communication step
    (|rate| h < pi): faster, the positions on the grid alias to another motion."""
    h = sc.simulation.communication_step
    limit = math.pi / h

    def check(path: str, rate: float) -> Found:
        if not abs(rate) < limit:
            yield path, (f"must be below pi / communication_step = {limit:.6g} rad/s in "
                         f"magnitude: faster, the samples at h = {h:g} s alias to another "
                         f"motion (got {rate:g})")

    for gi, group in enumerate(sc.groups):
        if isinstance(group.formation, CircleFormation):
            yield from check(f"groups[{gi}].formation.angular_rate", group.formation.angular_rate)
    for k, target in enumerate(sc.targets):
        tr = target.trajectory
        if isinstance(tr, CircleTrajectory):
            yield from check(f"targets[{k}].trajectory.angular_rate", tr.angular_rate)
        elif isinstance(tr, LissajousTrajectory):
            for j, rate in enumerate(tr.frequency):
                yield from check(f"targets[{k}].trajectory.frequency[{j}]", rate)


def _initial_positions(sc: Scenario) -> Found:
    """Every agent starts inside the divergence guard ``simulation.position_bound``."""
    bound = sc.simulation.position_bound
    for k, agent in enumerate(sc.agents):
        norm = math.hypot(*agent.position)
        if not norm <= bound:
            yield f"agents[{k}].position", (f"starts at |y| = {norm:.6g} m, beyond "
                                            f"simulation.position_bound = {bound:g} m (the run "
                                            "would stop at once as diverged)")


def _underground(sc: Scenario) -> Found:
    """With a ground, every agent starts above the floor's contact depth (else it has
    crashed at t0)."""
    world = sc.world
    if not world.ground:
        return
    for k, agent in enumerate(sc.agents):
        z = agent.position[2]
        if z < world.ground_height - CONTACT_DEPTH:
            yield f"agents[{k}].position", (f"starts at z = {z:.6g} m, below the ground "
                                            f"(world.ground_height = {world.ground_height:g} m): "
                                            "it would crash at once (or set world.ground = false)")


def _estimator(sc: Scenario) -> Found:
    """A Kalman filter needs a fix noise: its own ``fix_std`` or the applied one; the IMU
    filter needs plants with an IMU (and is the only one with a ``prediction`` choice); fixes
    less often than every step need a filter that knows it (or none)."""
    est, meas = sc.estimator, sc.measurement
    if (est.kind not in (EstimatorKind.NONE, EstimatorKind.CRAZYFLIE_EKF) and est.fix_std is None
            and meas.position_noise_std == 0):
        yield "estimator.fix_std", ("must be given when measurement.position_noise_std is 0 "
                                    "(the filter needs a fix noise > 0)")
    if est.kind is EstimatorKind.IMU_KALMAN:
        kinds = sorted({(a.plant or sc.plant).model.value for a in sc.agents
                        if (a.plant or sc.plant).fmu is None}
                       - {PlantKind.QUADCOPTER.value, PlantKind.CRAZYFLIE.value})
        if kinds:
            yield "estimator.kind", ("'imu-kalman' needs plants with IMU outputs (imu.acc.*): "
                                     f"the built-in 'quadcopter' or 'crazyflie' (got {', '.join(kinds)})")
    if est.kind is EstimatorKind.CRAZYFLIE_EKF:
        kinds = sorted({(a.plant or sc.plant).model.value if (a.plant or sc.plant).fmu is None
                        else "a third-party FMU" for a in sc.agents} - {PlantKind.CRAZYFLIE.value})
        if kinds:
            yield "estimator.kind", ("'crazyflie-ekf' needs the built-in 'crazyflie' plant (its IMU "
                                     f"and est.* inputs) for every agent (got {', '.join(kinds)})")
    if est.kind is not EstimatorKind.IMU_KALMAN and est.prediction is not ImuKalmanPrediction.HELD:
        yield "estimator.prediction", (f"'{est.prediction.value}' applies to estimator.kind = "
                                       f"'imu-kalman' only (got kind '{est.kind.value}')")
    if est.kind is EstimatorKind.COMMAND_KALMAN and meas.fix_every > 1:
        yield "measurement.fix_every", ("must be 1 with estimator.kind = 'command-kalman' (it "
                                        "expects a fix at every step; use 'imu-kalman')")
    if meas.outlier_probability > 0 and meas.outlier_distance == 0:
        yield "measurement.outlier_distance", "must be > 0 when outlier_probability > 0 (got 0)"


def _any_drag(sc: Scenario) -> bool:
    """Whether some agent's plant has drag (a third-party plant FMU may have)."""
    for agent in sc.agents:
        plant = agent.plant or sc.plant
        if plant.fmu is not None:
            return True
        defaults = plant_spec(plant.model).parameter_defaults
        if any(plant.parameters.get(n, defaults.get(n, 0.0)) > 0 for n in ("drag_xy", "drag_z")):
            return True
    return False


def _delay(sc: Scenario) -> Found:
    """The link delays must be shorter than the run (a buffer holds delay + 1 points)."""
    sim = sc.simulation
    n = whole_steps(sim.duration, sim.communication_step)
    for path, delay in (("measurement.delay_steps", sc.measurement.delay_steps),
                        ("radio.downlink.delay_steps", sc.radio.downlink.delay_steps)):
        if delay and n and delay >= n:
            yield path, f"must be < the {n} communication steps of the run (got {delay})"


def _communication_mode(sc: Scenario) -> Found:
    """Link settings belong to their mode: the base-station radio and latency are not
    used in decentralised mode, the per-link settings only there."""
    comm = sc.communication
    if comm.mode is CommunicationMode.BASE_STATION:
        if _set_by_hand(comm, "link", LinkRadio()):
            yield "communication.link", ("is used only by mode = 'decentralised' "
                                         "(got mode = 'base-station')")
        if comm.links:
            yield "communication.links", ("are used only by mode = 'decentralised' "
                                          "(got mode = 'base-station')")
        return
    own = sc.radio.model_fields_set - {"downlink"}
    if (sc.radio.model_copy(update={"downlink": Downlink()}) != Radio()
            or (_set_by_hand(sc, "radio", Radio()) and (own or not sc.radio.model_fields_set))):
        yield "radio", ("is the link to the base station: in mode = 'decentralised' set "
                        "communication.link (and communication.links) instead")
    if _set_by_hand(sc.radio, "downlink", Downlink()):
        yield "radio.downlink", ("is the base station's command link: in mode = 'decentralised' "
                                 "each agent computes its own command on board (no command link)")
    if sc.measurement.delay_steps:
        yield "measurement.delay_steps", (
            "is the base station's latency: in mode = 'decentralised' set "
            f"communication.link.latency_steps instead (got {sc.measurement.delay_steps})")


def _set_by_hand(record: BaseModel, field: str, default: BaseModel) -> bool:
    """Whether ``record.field`` was given with another value than ``default``, or given at
    all but not written out in full (``link = {}``, ``[radio]``): a table with every field
    at its default is how a run's record writes the scenario (run.json), and reads back."""
    value = getattr(record, field)
    if value != default:
        return True
    return field in record.model_fields_set and value.model_fields_set != set(type(value).model_fields)


def _link_fields(sc: Scenario) -> Found:
    """Every link's settings (the default, and each override as it applies)."""
    comm = sc.communication
    yield from _loss_fields(comm.link, "communication.link")
    for k, override in enumerate(comm.links):
        given = override.model_fields_set
        for path, message in _loss_fields(comm.settings(override), f"communication.links[{k}]"):
            field = path.rsplit(".", 1)[1]
            concerned = {field} | ({"loss_good"} if field == "p_good_to_bad" else set())
            if "loss" in given or concerned & given:  # else the default's own problem
                yield path, message


def _link_names(sc: Scenario) -> Found:
    """Each override names a directed link of the graph (``sink`` listens to ``source``:
    an edge between them or a link source -> sink), at most once."""
    agents = {a.name for a in sc.agents}
    listens = {(e.between[0], e.between[1]) for e in sc.graph.edges}
    listens |= {(b, a) for a, b in listens} | {(link.source, link.sink) for link in sc.graph.links}
    first: dict[tuple[str, str], int] = {}
    for k, override in enumerate(sc.communication.links):
        pair = (override.source, override.sink)
        unknown = [f for f, name in (("source", pair[0]), ("sink", pair[1])) if name not in agents]
        for field in unknown:
            yield f"communication.links[{k}].{field}", _unknown_agent(getattr(override, field), agents)
        if unknown:
            continue
        if pair not in listens:
            yield f"communication.links[{k}]", (
                f"{pair[0]} -> {pair[1]} is not a link of the graph ({pair[1]} does not listen "
                f"to {pair[0]}: no graph.edges or graph.links entry joins them)")
        elif pair in first:
            yield f"communication.links[{k}]", (
                f"duplicate link {pair[0]} -> {pair[1]} (first at communication.links[{first[pair]}])")
        else:
            first[pair] = k


def _link_latency(sc: Scenario) -> Found:
    """Every link's latency must be shorter than the run (as the base station's)."""
    sim, comm = sc.simulation, sc.communication
    n = whole_steps(sim.duration, sim.communication_step)
    if not n:  # no grid, or no step: the duration's problem (_time_grid)
        return
    for where, settings in (("communication.link", comm.link),
                            *((f"communication.links[{k}]", comm.settings(o))
                              for k, o in enumerate(comm.links)
                              if "latency_steps" in o.model_fields_set)):
        if settings.latency_steps >= n:
            yield f"{where}.latency_steps", (f"must be < the {n} communication steps of the run "
                                             f"(got {settings.latency_steps})")


# Each check with the top-level sections it reads: it runs when all of them are valid.
_CHECKS: tuple[tuple[Callable[[Scenario], Found], frozenset[str]], ...] = (
    (_names, frozenset({"agents", "groups", "targets"})),
    (_membership, frozenset({"agents", "groups"})),
    (_formation_sizes, frozenset({"groups"})),
    (_graph_names, frozenset({"groups", "targets", "graph"})),
    (_waypoints, frozenset({"targets"})),
    (_time_grid, frozenset({"simulation", "targets", "groups"})),
    (_controller_form, frozenset({"controller"})),
    (_plant_parameters, frozenset({"plant", "agents"})),
    (_crazyflie, frozenset({"plant", "agents", "simulation"})),
    (integration_step_problems, frozenset({"plant", "agents", "simulation"})),
    (_record_grid, frozenset({"simulation", "outputs", "targets", "groups"})),
    (_radio, frozenset({"radio"})),
    (_communication_mode, frozenset({"communication", "radio", "measurement"})),
    (_link_fields, frozenset({"communication"})),
    (_link_names, frozenset({"communication", "graph", "agents"})),
    (_link_latency, frozenset({"communication", "simulation"})),
    (_wind, frozenset({"wind", "plant", "agents", "simulation"})),
    (_rates, frozenset({"groups", "targets", "simulation"})),
    (_initial_positions, frozenset({"agents", "simulation"})),
    (_underground, frozenset({"agents", "world"})),
    (_estimator, frozenset({"estimator", "measurement", "plant", "agents"})),
    (_delay, frozenset({"simulation", "measurement", "radio"})),
    (_initial_state, frozenset({"controller", "agents"})),
    (failure_problems, frozenset({"failures", "simulation", "agents"})),
    (lps_problems, frozenset({"lps", "measurement", "simulation"})),
)


_NAME_CHECKS = (_names, _membership, _graph_names)
_GRAPH_SECTIONS = frozenset({"agents", "groups", "targets", "graph"})
# what the certificate reads besides the graph and the controller
_CERTIFICATE_SECTIONS = frozenset({"simulation", "measurement", "radio", "plant", "communication"})


@dataclass(frozen=True, slots=True)
class Findings:
    """The cross-field problems of a scenario, and how far its theory could be checked.

    ``problems``: ``(path, message)`` in file order.  ``certifiable``: the certificate can
    be computed (a valid controller and a name-consistent graph, the sections it reads
    valid).  ``controller_ok``: besides, N(s) is SNI with N(0) < 0; ``theory_ok``: and
    Assumptions 1-3 hold, so the certificate's stability verdict is the run's (the
    ``unstable`` stage runs; with only ``controller_ok`` on the pinned modes).
    """

    problems: tuple[tuple[str, str], ...]
    certifiable: bool
    controller_ok: bool
    theory_ok: bool


def semantic_problems(sc: Scenario, *, base_dir: Path, valid: frozenset[str] | None = None,
                      memo: TheoryMemo | None = None) -> Findings:
    """Every cross-field problem of ``sc`` (:class:`Findings`), every check that can run.

    ``valid``: the top-level sections that passed the schema (None: all of them); a check
    that reads another section is skipped.  The SNI check runs on a valid controller, the
    Assumptions on a name-consistent graph, whatever else is wrong.  ``memo``: a
    :class:`~niswarm.models.TheoryMemo` of the caller's plan (the SNI test and the
    Assumptions of an N(s) or graph an earlier case had are served from it).
    """
    valid = frozenset(Scenario.model_fields) if valid is None else valid
    problems: list[tuple[str, str]] = []
    names_ok = True
    for check, needs in _CHECKS:
        found = list(check(sc)) if needs <= valid else None
        problems.extend(found or ())
        if check in _NAME_CHECKS and (found is None or found):
            names_ok = False
    if {"controller", "plant", "agents"} <= valid:
        problems.extend(_fmu_paths(sc, base_dir))
    controller_ok = "controller" in valid and not any(True for _ in _controller_form(sc))
    graph_ok = names_ok and _GRAPH_SECTIONS <= valid
    sni = controller_problems(sc, memo) if controller_ok else []
    graph = assumption_problems(sc, memo) if graph_ok else []
    problems += [*sni, *graph]
    certifiable = (controller_ok and graph_ok and _CERTIFICATE_SECTIONS <= valid
                   and not any(True for _ in _time_limits(sc)))  # a step the run can take
    return Findings(tuple(problems), certifiable, certifiable and not sni,
                    certifiable and not sni and not graph)
