"""The scenario: a frozen, validated record of everything one run needs.

A scenario file (TOML) is the single source of truth for a run: agents, groups,
targets, formations, the communication graph, the controller N(s) and sigma, the
simulation steps, the seed and the outputs.  Every record here is immutable
(``frozen=True``) and rejects unknown keys (``extra="forbid"``).  Runtime state
(FMU instances, buffers) lives elsewhere — see ``niswarm.orchestrator`` execution.

Units are SI throughout (m, s, rad, m/s); positions are ENU world coordinates with
+Z up.  ``docs/scenario.md`` documents every field with an example.
"""

from __future__ import annotations

import enum
import math
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, field_validator

from niswarm.models import ImuKalmanPrediction, PlantKind

from ._lps_format import DEFAULT_ANCHORS, Anchor, FixBias, Lps, LpsMode
from ._records import Record as _Record
from ._records import Vec3

__all__ = [
    "Vec3",
    "Simulation",
    "TransferFunctionSpec",
    "StateSpaceSpec",
    "ControllerStart",
    "AxisStates",
    "FmuOverride",
    "FmuProcess",
    "Controller",
    "PlantKind",
    "Plant",
    "Agent",
    "StaticTrajectory",
    "StaticThenVelocityTrajectory",
    "WaypointsTrajectory",
    "CircleTrajectory",
    "LissajousTrajectory",
    "Trajectory",
    "Target",
    "CircleFormation",
    "ConstantFormation",
    "PiecewiseFormation",
    "PiecewiseSegment",
    "Formation",
    "Group",
    "Edge",
    "Link",
    "Pin",
    "Graph",
    "Measurement",
    "LossModel",
    "Downlink",
    "Radio",
    "Turbulence",
    "Wind",
    "EstimatorKind",
    "Estimator",
    "CommunicationMode",
    "LinkRadio",
    "LinkOverride",
    "Communication",
    "FailureMode",
    "Failure",
    "Lps",
    "LpsMode",
    "Anchor",
    "FixBias",
    "DEFAULT_ANCHORS",
    "ReplayBackend",
    "Outputs",
    "World",
    "CONTACT_DEPTH",
    "Scenario",
]

_NAME_PATTERN = r"^[A-Za-z_][A-Za-z0-9_\-]*$"

Name = Annotated[str, Field(pattern=_NAME_PATTERN, min_length=1, max_length=64,
                            description="identifier: letters, digits, '_' or '-'")]


# --------------------------------------------------------------------------- simulation
class Simulation(_Record):
    """Time grid: communication points t_k = start_time + k * communication_step."""

    duration: float = Field(gt=0, description="simulated time [s]; a whole number of communication steps")
    communication_step: float = Field(0.01, gt=0, description="master's exchange period h [s]")
    integration_step: float = Field(0.001, gt=0, description="FMU-internal RK4 step [s]")
    start_time: float = Field(0.0, description="t0 [s]")
    position_bound: float = Field(
        1e6, gt=0, description="a run whose agent leaves ‖y_i‖ ≤ position_bound [m] stops as "
                               "diverged (status names the agent and time)")
    fmi: Literal[2, 3] = Field(
        2, description="FMI version niswarm builds its own FMUs as: 2 (FMI 2.0 Co-Simulation) "
                       "or 3 (their FMI 3.0 twins, the same C core: the same results bit for bit)")


# --------------------------------------------------------------------------- controller
class TransferFunctionSpec(_Record):
    """N(s) = num(s) / den(s), coefficients highest power first."""

    num: tuple[float, ...] = Field(min_length=1)
    den: tuple[float, ...] = Field(min_length=1)


class StateSpaceSpec(_Record):
    """N(s) = C (sI - A)^-1 B + D for one axis (SISO: B is n x 1, C is 1 x n, D is 1 x 1)."""

    A: tuple[tuple[float, ...], ...]
    B: tuple[tuple[float, ...], ...]
    C: tuple[tuple[float, ...], ...]
    D: tuple[tuple[float, ...], ...]


class ControllerStart(enum.StrEnum):
    """Initial controller state x_c(0).

    ``zero``: x_c(0) = 0, as in the paper, so u(0+) = sigma * N(inf) * xi(0) (a large first
    command when agents start far from their slots).  ``bumpless``: x_c(0) is the
    least-norm state with u(0+) = 0 on every axis (needs N(inf) = 0 or a non-zero C).
    ``explicit``: x_c(0) as given in ``controller.initial_state`` (zero for agents it
    does not name), in the coordinates of the controller's realisation.
    """

    ZERO = "zero"
    BUMPLESS = "bumpless"
    EXPLICIT = "explicit"


class AxisStates(_Record):
    """One agent's controller state x_c(0) per axis: n_c values each (the realisation's
    coordinates: ``state_space`` as written, or the controllable canonical form of
    ``transfer_function``)."""

    x: tuple[float, ...] = Field(min_length=1)
    y: tuple[float, ...] = Field(min_length=1)
    z: tuple[float, ...] = Field(min_length=1)


class FmuProcess(enum.StrEnum):
    """Where a third-party FMU's native code runs.

    ``out`` (the default): in a worker process of its own, so a crash (segfault, abort,
    ``exit``) or a hang ends the run with a ``failed`` status and the results so far instead
    of taking niswarm down.  ``in``: inside niswarm's process (fastest; for trusted FMUs).
    """

    IN = "in"
    OUT = "out"


DEFAULT_MEMORY_LIMIT = 2 * 1024**3  # [B] an out-of-process FMU worker's RLIMIT_DATA (2 GiB)
MIN_MEMORY_LIMIT = 256 * 1024**2  # [B] below it the worker's Python (≈ 130-210 MB) cannot run


class FmuOverride(_Record):
    """Use a third-party FMI 2.0 Co-Simulation FMU in place of ours.

    ``ports`` maps niswarm port names (e.g. ``xi.x``, ``u.x``, ``pos.x``, ``a_cmd.x``)
    to the FMU's variable names; unmapped ports keep their niswarm name.
    ``path`` is relative to the scenario file.  ``process`` chooses where it runs
    (:class:`FmuProcess`); out of process, an FMI call that takes longer than
    ``call_timeout`` seconds ends the run as hung, and the worker process may hold at most
    ``memory_limit`` bytes of data (``RLIMIT_DATA``: heap and private mappings; a leaking FMU
    then ends the run as ``failed: … out of memory …``).
    """

    path: str = Field(min_length=1)
    ports: dict[str, str] = Field(default_factory=dict)
    parameters: dict[str, float] = Field(default_factory=dict)
    process: FmuProcess = FmuProcess.OUT
    call_timeout: float = Field(10.0, gt=0, le=86400.0,
                                description="[s] per FMI call, out of process only")
    memory_limit: int = Field(DEFAULT_MEMORY_LIMIT, ge=MIN_MEMORY_LIMIT, le=2**50,
                              description="[B] data the worker process may hold (RLIMIT_DATA), "
                                          "out of process only")


class Controller(_Record):
    """The outer loop u_i = sigma * N(s) * xi_i, applied on x, y and z independently.

    ``start`` chooses the controller's initial state (see :class:`ControllerStart`).
    """

    sigma: float = Field(20.0, gt=0, description="gain sigma > 0")
    transfer_function: TransferFunctionSpec | None = None
    state_space: StateSpaceSpec | None = None
    start: ControllerStart = ControllerStart.ZERO
    fmu: FmuOverride | None = None
    # --- scenario expressiveness (issue 11): explicit initial controller state ---
    initial_state: dict[str, AxisStates] = Field(
        default_factory=dict, description="agent name -> x_c(0) per axis (start = 'explicit')")


# --------------------------------------------------------------------------- plants and agents
class Plant(_Record):
    """Plant model and parameter overrides (FMU parameter names, e.g. ``mass``)."""

    model: PlantKind = PlantKind.QUADCOPTER
    parameters: dict[str, float] = Field(default_factory=dict)
    fmu: FmuOverride | None = None


class Agent(_Record):
    name: Name
    position: Vec3 = Field(description="initial position [m]")
    velocity: Vec3 = Field((0.0, 0.0, 0.0), description="initial velocity [m/s]")
    yaw: float = Field(0.0, description="initial yaw [rad]")
    plant: Plant | None = Field(None, description="overrides the scenario-wide [plant]")


# --------------------------------------------------------------------------- targets
class StaticTrajectory(_Record):
    kind: Literal["static"]
    position: Vec3


class StaticThenVelocityTrajectory(_Record):
    """Holds ``position`` until ``t_start``, then moves at constant ``velocity``."""

    kind: Literal["static-then-velocity"]
    position: Vec3
    t_start: float = Field(ge=0, description="event time [s]")
    velocity: Vec3 = Field(description="[m/s]")


class WaypointsTrajectory(_Record):
    """C2 cubic spline through waypoints, at rest at both ends; holds outside [t0, tN]."""

    kind: Literal["waypoints"]
    times: tuple[float, ...] = Field(min_length=2, description="strictly increasing [s]")
    positions: tuple[Vec3, ...] = Field(min_length=2)


class CircleTrajectory(_Record):
    """centre + radius * (cos(rate t + phase), sin(rate t + phase), 0).

    With ``t_start``: held at the start point (angle ``phase``) until ``t_start``, then
    the angle is rate (t - t_start) + phase.
    """

    kind: Literal["circle"]
    centre: Vec3
    radius: float = Field(gt=0)
    angular_rate: float = Field(description="[rad/s]")
    phase: float = 0.0
    t_start: float | None = Field(None, description="static until this time [s] (an event)")


class LissajousTrajectory(_Record):
    """centre + amplitude * sin(frequency t + phase), per axis.

    With ``t_start``: held at centre + amplitude * sin(phase) until ``t_start``, then
    frequency (t - t_start) replaces frequency t.
    """

    kind: Literal["lissajous"]
    centre: Vec3
    amplitude: Vec3
    frequency: Vec3 = Field(description="[rad/s] per axis")
    phase: Vec3 = (0.0, 0.0, 0.0)
    t_start: float | None = Field(None, description="static until this time [s] (an event)")


Trajectory = Annotated[
    StaticTrajectory | StaticThenVelocityTrajectory | WaypointsTrajectory | CircleTrajectory | LissajousTrajectory,
    Field(discriminator="kind"),
]


class Target(_Record):
    name: Name
    trajectory: Trajectory


# --------------------------------------------------------------------------- formations
def _positive_number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("must be a number or a list of numbers")
    if not (math.isfinite(value) and value > 0):
        raise ValueError("must be > 0 and finite")
    return float(value)


def _radii(value: Any) -> float | tuple[float, ...]:
    """One radius for the group, or one per agent: a single message either way."""
    if isinstance(value, (list, tuple)):
        if not value:
            raise ValueError("needs at least one radius")
        return tuple(_positive_number(v) for v in value)
    return _positive_number(value)


class CircleFormation(_Record):
    """The paper's rotating circle h_i(t) = radius (cos(rate t + phase_i), sin(rate t + phase_i), z).

    ``radius`` is one value for the group or one per agent (radius_i).
    """

    kind: Literal["circle"]
    radius: Annotated[float | tuple[float, ...], BeforeValidator(_radii)] = Field(
        description="[m] > 0, one for the group or one per group agent")
    angular_rate: float = Field(description="[rad/s]")
    phases: tuple[float, ...] = Field(min_length=1, description="one phase per group agent [rad]")
    z: float = Field(0.0, description="vertical offset [m]")


class ConstantFormation(_Record):
    kind: Literal["constant"]
    offsets: tuple[Vec3, ...] = Field(min_length=1, description="one offset per group agent [m]")


class PiecewiseSegment(_Record):
    t_start: float = Field(description="segment start [s]")
    offsets: tuple[Vec3, ...] = Field(min_length=1)


class PiecewiseFormation(_Record):
    """Piecewise-constant offsets; segment k holds from its t_start until the next one."""

    kind: Literal["piecewise"]
    segments: tuple[PiecewiseSegment, ...] = Field(min_length=1)


Formation = Annotated[
    CircleFormation | ConstantFormation | PiecewiseFormation,
    Field(discriminator="kind"),
]


class Group(_Record):
    """One subgroup V_i, in the order given; its formation offsets follow ``agents``."""

    name: Name
    agents: tuple[Name, ...] = Field(min_length=1)
    formation: Formation


# --------------------------------------------------------------------------- graph
class Edge(_Record):
    """Undirected weighted edge between two agents of the same group."""

    between: tuple[Name, Name]
    weight: float = Field(1.0, gt=0)


class Link(_Record):
    """Directed edge between groups: ``sink`` listens to ``source``; weight may be signed."""

    source: Name
    sink: Name
    weight: float = Field(1.0)

    @field_validator("weight")
    @classmethod
    def _nonzero(cls, value: float) -> float:
        if value == 0:
            raise ValueError("must be non-zero")
        return value


class Pin(_Record):
    """Pinning edge target -> agent with gain g > 0."""

    target: Name
    agent: Name
    gain: float = Field(1.0, gt=0)


class Graph(_Record):
    edges: tuple[Edge, ...] = ()
    links: tuple[Link, ...] = ()
    pins: tuple[Pin, ...] = Field(min_length=1)


# --------------------------------------------------------------------------- outputs
class ReplayBackend(enum.StrEnum):
    VISER = "viser"
    MESHCAT = "meshcat"


class Measurement(_Record):
    """What the base station sees: the true positions plus zero-mean Gaussian noise.

    ``position_noise_std`` [m] per axis, drawn from the run's seeded generator at every
    communication point (the paper's Loco Positioning system quotes 0.1 m accuracy), then
    delayed by ``delay_steps`` communication steps (the radio link; before the first
    delayed sample arrives the initial measurement is held).  Recorded ``y`` stays the true
    position; ``xi`` is computed from the measured one.
    """

    position_noise_std: float = Field(0.0, ge=0, description="[m] per axis")
    delay_steps: int = Field(0, ge=0, description="link latency in communication steps")
    # Loco Positioning fixes (issue 10, docs/realism.md): one fix every `fix_every`
    # communication steps (held in between without an estimator), each an outlier with
    # `outlier_probability`, displaced `outlier_distance` in a uniform random direction.
    fix_every: int = Field(1, ge=1, description="fix period [communication steps]")
    outlier_probability: float = Field(0.0, ge=0, lt=1, description="P(outlier) per fix")
    outlier_distance: float = Field(0.0, ge=0, description="[m] displacement of an outlier")


# --------------------------------------------------------------------------- flight realism
# (issue 10: radio, wind; docs/realism.md gives every field's source)
class LossModel(enum.StrEnum):
    """How the radio drops position packets (``radio.loss``).

    ``none``: every packet arrives.  ``bernoulli``: each packet is lost independently with
    ``loss_probability``.  ``gilbert-elliott``: a two-state Markov chain per link (good,
    bad) moves at every packet with ``p_good_to_bad`` / ``p_bad_to_good`` and loses the
    packet with ``loss_good`` / ``loss_bad`` in that state: bursts of mean length
    1 / ``p_bad_to_good`` packets when ``loss_bad = 1``.
    """

    NONE = "none"
    BERNOULLI = "bernoulli"
    GILBERT_ELLIOTT = "gilbert-elliott"


class Downlink(_Record):
    """The command link of every agent from the base station (``[radio.downlink]``; one
    independent link each; base-station mode only: in decentralised mode the controller
    runs on board).

    The command u_i computed at point k reaches agent i at point k + ``delay_steps``
    unless it is lost (loss fields as in :class:`Radio`, drawn from the command link's
    own stream of the scenario's ``seed``); the agent applies the last command it
    received, held over the step, and zero (hover) until the first one arrives.
    """

    loss: LossModel = LossModel.NONE
    loss_probability: float = Field(0.0, ge=0, lt=1, description="bernoulli: P(lost) per command")
    p_good_to_bad: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(good -> bad) per command")
    p_bad_to_good: float = Field(1.0, gt=0, le=1, description="gilbert-elliott: P(bad -> good) per command")
    loss_good: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the good state")
    loss_bad: float = Field(1.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the bad state")
    delay_steps: int = Field(0, ge=0, description="command latency [communication steps]")


class Radio(_Record):
    """The position link of every agent to the base station (one independent link each).

    A position report is sent every ``uplink_every`` communication steps (the first, at
    t0, always arrives: the base station knows where the agents start); a lost report or
    a step without one leaves the base station holding the last value it received.  The
    losses are drawn from their own stream of the scenario's ``seed`` (the position noise
    keeps its stream).  The radio acts after ``measurement.position_noise_std`` and before
    ``measurement.delay_steps`` (the latency).  ``downlink``: the command link back to the
    agents (:class:`Downlink`).
    """

    loss: LossModel = LossModel.NONE
    loss_probability: float = Field(0.0, ge=0, lt=1, description="bernoulli: P(lost) per packet")
    p_good_to_bad: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(good -> bad) per packet")
    p_bad_to_good: float = Field(1.0, gt=0, le=1, description="gilbert-elliott: P(bad -> good) per packet")
    loss_good: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the good state")
    loss_bad: float = Field(1.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the bad state")
    uplink_every: int = Field(1, ge=1, description="position report period [communication steps]")
    downlink: Downlink = Downlink()


class Turbulence(enum.StrEnum):
    """Gusts on top of the mean wind (``wind.turbulence``): ``none`` or ``dryden``."""

    NONE = "none"
    DRYDEN = "dryden"


class Wind(_Record):
    """The air velocity at every agent: a constant ``mean`` plus turbulence.

    The plants feel it through their drag (``drag_xy``, ``drag_z`` [1/s]: the force is
    ``-m D (v - wind)``).  Dryden turbulence (MIL-F-8785C) is carried past each vehicle
    at the mean horizontal wind speed, an independent realisation per agent, drawn from
    the wind's own stream of ``seed``; ``sigma`` and ``length_scale`` are given along the
    mean wind, across it and vertically.  Defaults of ``length_scale``: the low-altitude
    model at its lowest height, 10 ft: L_w = 10 ft, L_u = L_v = 10 ft / (0.177 +
    0.000823 * 10)^1.2 (docs/realism.md).
    """

    mean: Vec3 = Field((0.0, 0.0, 0.0), description="constant wind, ENU [m/s]")
    turbulence: Turbulence = Turbulence.NONE
    sigma: Vec3 = Field((0.0, 0.0, 0.0), description="dryden: std along, across, vertical [m/s]")
    length_scale: Vec3 = Field((23.05, 23.05, 3.048),
                               description="dryden: L_u, L_v, L_w [m]")


class EstimatorKind(enum.StrEnum):
    """What turns the fixes into the position the agent reports (``estimator.kind``):
    ``none`` (the raw fix), ``command-kalman`` (a steady-state Kalman filter on the
    constant-velocity model driven by the agent's acceleration command) or ``imu-kalman``
    (the on-board estimator FMU per agent: a Kalman filter fusing the plant's IMU with the
    fixes, with an innovation gate) or ``crazyflie-ekf`` (the Crazyflie firmware's own
    error-state EKF per agent, fusing the IMU with UWB ranges or TDoA; the ``crazyflie``
    plant's controller flies on its estimate: docs/quadcopter.md, "The on-board EKF")."""

    NONE = "none"
    COMMAND_KALMAN = "command-kalman"
    IMU_KALMAN = "imu-kalman"
    CRAZYFLIE_EKF = "crazyflie-ekf"


class Estimator(_Record):
    """The agent's position estimator, between the fixes and the radio.

    ``acceleration_psd`` q [m²/s³] is the white-acceleration intensity the filter
    allows beyond the command (inner-loop lag, drag, wind): smaller smooths more and
    trusts the command more.  ``fix_std`` [m] is the filter's fix noise (default: the
    ``measurement.position_noise_std`` actually applied).  ``prediction`` (``imu-kalman``
    only): what drives its prediction over [t_{k-1}, t_k]: ``held`` (the IMU sample at
    t_{k-1}; the default) or ``interval`` (the trapezoid of the samples at t_{k-1} and t_k,
    half a step less lag; docs/realism.md).
    """

    kind: EstimatorKind = EstimatorKind.NONE
    acceleration_psd: float = Field(0.01, gt=0, description="q [m^2/s^3]")
    fix_std: float | None = Field(None, gt=0, description="[m]; default measurement.position_noise_std")
    # imu-kalman only (docs/realism.md)
    bias_psd: float = Field(1e-4, ge=0, description="imu-kalman: bias random walk q_b [m^2/s^5]")
    gate: float = Field(16.27, ge=0, description="imu-kalman: innovation gate on d^2 (chi^2, 3 dof); 0: none")
    prediction: ImuKalmanPrediction = Field(
        ImuKalmanPrediction.HELD,
        description="imu-kalman: the acceleration over [t_k-1, t_k]: held (the sample at t_k-1) "
                    "or interval (the trapezoid of the samples at t_k-1 and t_k)")


# --------------------------------------------------------------------------- communication
# (issue 10 item 6: the paper's Section V remark; docs/realism.md, "Decentralised mode")
class CommunicationMode(enum.StrEnum):
    """Who computes xi (``communication.mode``).

    ``base-station``: one station receives every agent's position (``[radio]``,
    ``measurement.delay_steps``) and computes xi = L_f (y - h) + L_tau r for all.
    ``decentralised``: each agent computes its own xi_i from its own position (no link)
    and the positions its neighbours broadcast, one radio link per directed edge j -> i
    of the graph (``communication.link`` and ``communication.links``).
    """

    BASE_STATION = "base-station"
    DECENTRALISED = "decentralised"


class LinkRadio(_Record):
    """One directed agent-to-agent link j -> i (decentralised mode): j's position messages
    to i, broadcast every ``broadcast_every`` communication steps, lost by the loss model
    (fields as in :class:`Radio`), delivered ``latency_steps`` steps after they are sent;
    i holds the last message it received (the one sent at t0 always arrives)."""

    loss: LossModel = LossModel.NONE
    loss_probability: float = Field(0.0, ge=0, lt=1, description="bernoulli: P(lost) per message")
    p_good_to_bad: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(good -> bad) per message")
    p_bad_to_good: float = Field(1.0, gt=0, le=1, description="gilbert-elliott: P(bad -> good) per message")
    loss_good: float = Field(0.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the good state")
    loss_bad: float = Field(1.0, ge=0, le=1, description="gilbert-elliott: P(lost) in the bad state")
    latency_steps: int = Field(0, ge=0, description="delivery delay [communication steps]")
    broadcast_every: int = Field(1, ge=1, description="message period [communication steps]")


class LinkOverride(LinkRadio):
    """The settings of one directed link ``source`` -> ``sink`` (``sink`` listens to
    ``source``).  Fields given replace those of ``communication.link``; the others are
    inherited, except that an override giving ``loss`` takes the whole loss model (its
    parameters) from itself."""

    source: Name
    sink: Name


class Communication(_Record):
    """How positions reach the agents' controllers (see :class:`CommunicationMode`).

    ``link``: the default of every directed link (decentralised mode only);
    ``links``: per-link overrides.
    """

    mode: CommunicationMode = CommunicationMode.BASE_STATION
    link: LinkRadio = LinkRadio()
    links: tuple[LinkOverride, ...] = ()

    def settings(self, override: LinkOverride | None) -> LinkRadio:
        """The settings in force on a link: ``link`` changed by ``override`` (None: none)."""
        if override is None:
            return self.link
        given = override.model_fields_set - {"source", "sink"}
        base = LinkRadio(latency_steps=self.link.latency_steps,
                         broadcast_every=self.link.broadcast_every) if "loss" in given else self.link
        return base.model_copy(update={name: getattr(override, name) for name in given})


class FailureMode(enum.StrEnum):
    """How an agent fails (``failures[].mode``, docs/realism.md).

    ``motor-stop``: its motors stop (the plant's ``motors_off`` input): a quadcopter loses
    its thrust and falls, a double integrator falls at g.  ``land``: it leaves the
    formation and descends to the ground below it under an on-board landing command.
    """

    MOTOR_STOP = "motor-stop"
    LAND = "land"


LANDING_SPEED = 0.3  # [m/s] default descent speed limit of a landing agent


class Failure(_Record):
    """One agent failure: at ``t`` the agent fails (``mode``); ``detection_delay`` later
    the base station removes it from the graph and certifies the graph that remains."""

    agent: Name
    t: float = Field(description="failure time [s]: a communication point of the run")
    mode: FailureMode
    detection_delay: float = Field(0.0, ge=0, description="[s] until the base station "
                                   "removes the agent; a whole number of steps")
    landing_speed: float = Field(LANDING_SPEED, gt=0, le=10.0,
                                 description="land: speed limit of the descent [m/s]")


class Outputs(_Record):
    csv: bool | None = Field(None, description=(
        "write results.csv: true always, false never; unset: when the table holds at most "
        "1,000,000 values (rows x columns, about 20 MB of text; results.CSV_AUTO_VALUES)"))
    replay: tuple[ReplayBackend, ...] = ()
    plots: bool = False
    record_every: int = Field(1, ge=1, description="record every k-th communication point")


# --------------------------------------------------------------------------- world
CONTACT_DEPTH = 0.01  # [m] an agent below the floor by more than this has crashed


class World(_Record):
    """What the vehicles fly in besides the air: the ground.

    With ``ground`` (the default) the floor is the plane z = ``ground_height`` (ENU, +z
    up): an agent that goes below it by more than 1 cm (``CONTACT_DEPTH``) has crashed —
    a failure in the status and metrics — and rests on the floor where it hit from then
    on (docs/realism.md, "The ground").  ``ground = false``: no floor (agents fall on).
    """

    ground: bool = Field(True, description="an agent that reaches the floor crashes and rests there")
    ground_height: float = Field(0.0, description="the floor's height z [m] (ENU)")


# --------------------------------------------------------------------------- scenario
class Scenario(_Record):
    """A complete run description (see docs/scenario.md)."""

    name: Name
    description: str = ""
    seed: int = Field(0, ge=0, description="seed of the run's numpy.random.Generator")
    simulation: Simulation
    controller: Controller
    plant: Plant = Plant()
    agents: tuple[Agent, ...] = Field(min_length=1)
    groups: tuple[Group, ...] = Field(min_length=1)
    targets: tuple[Target, ...] = Field(min_length=1)
    graph: Graph
    measurement: Measurement = Measurement()
    radio: Radio = Radio()
    wind: Wind = Wind()
    world: World = World()
    estimator: Estimator = Estimator()
    communication: Communication = Communication()
    failures: tuple[Failure, ...] = ()
    lps: Lps = Lps()
    outputs: Outputs = Outputs()
