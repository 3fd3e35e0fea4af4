"""The one mapping scenario -> base-station model (``niswarm.models`` knows no scenario).

Every target and formation kind of the scenario format has a counterpart record in
``niswarm.models`` (same formulas, parameters named after the scenario's agents,
targets and groups); :func:`base_station_of` builds the base-station model of a
validated scenario and :func:`base_station_request` the FMU request for it.
"""

from __future__ import annotations

from functools import singledispatch

from niswarm.fmus import FmuRequest
from niswarm.models import (
    FormationCircle,
    FormationConstant,
    FormationPath,
    FormationPiecewise,
    StaticModel,
    TargetCircle,
    TargetLissajous,
    TargetPath,
    TargetRamp,
    TargetStatic,
    TargetWaypoints,
    base_station_model,
)

from ..scenario import (
    CircleFormation,
    CircleTrajectory,
    ConstantFormation,
    LissajousTrajectory,
    PiecewiseFormation,
    Scenario,
    StaticThenVelocityTrajectory,
    StaticTrajectory,
    WaypointsTrajectory,
    scenario_topology,
)

__all__ = ["base_station_of", "base_station_request", "formation_path", "target_path"]


@singledispatch
def target_path(trajectory: object) -> TargetPath:
    """The base-station record of a scenario trajectory."""
    raise TypeError(f"no base-station target for {type(trajectory).__name__}")


@target_path.register
def _(tr: StaticTrajectory) -> TargetPath:
    return TargetStatic(tuple(tr.position))


@target_path.register
def _(tr: StaticThenVelocityTrajectory) -> TargetPath:
    return TargetRamp(tuple(tr.position), tuple(tr.velocity), tr.t_start)


@target_path.register
def _(tr: WaypointsTrajectory) -> TargetPath:
    return TargetWaypoints(tuple(tr.times), tuple(tuple(p) for p in tr.positions))


@target_path.register
def _(tr: CircleTrajectory) -> TargetPath:
    return TargetCircle(tuple(tr.centre), tr.radius, tr.angular_rate, tr.phase, tr.t_start)


@target_path.register
def _(tr: LissajousTrajectory) -> TargetPath:
    return TargetLissajous(tuple(tr.centre), tuple(tr.amplitude), tuple(tr.frequency),
                           tuple(tr.phase), tr.t_start)


@singledispatch
def formation_path(formation: object) -> FormationPath:
    """The base-station record of a scenario formation."""
    raise TypeError(f"no base-station formation for {type(formation).__name__}")


@formation_path.register
def _(f: CircleFormation) -> FormationPath:
    radius = tuple(f.radius) if isinstance(f.radius, tuple | list) else f.radius
    return FormationCircle(radius, f.angular_rate, tuple(f.phases), f.z)


@formation_path.register
def _(f: ConstantFormation) -> FormationPath:
    return FormationConstant(tuple(tuple(o) for o in f.offsets))


@formation_path.register
def _(f: PiecewiseFormation) -> FormationPath:
    return FormationPiecewise(tuple(s.t_start for s in f.segments),
                              tuple(tuple(tuple(o) for o in s.offsets) for s in f.segments))


def base_station_of(scenario: Scenario) -> StaticModel:
    """The base-station model of a validated scenario: agents group by group, targets
    in the scenario's order."""
    return base_station_model(scenario_topology(scenario),
                              [target_path(t.trajectory) for t in scenario.targets],
                              [formation_path(g.formation) for g in scenario.groups])


def base_station_request(scenario: Scenario) -> FmuRequest:
    """The FMU request of the scenario's base station."""
    return FmuRequest(base_station_of(scenario), scenario.simulation.integration_step)
