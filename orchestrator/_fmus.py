"""From a scenario to FMU files: which of our FMUs it needs, built into a folder.

This is the one mapping scenario → FMU requests (``niswarm.fmus`` knows models and
builds, not scenarios).  Third-party FMUs the scenario names are not built.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from niswarm.fmus import BuiltFmu, FmuRequest, build_all, build_fmu, controller_request, plant_request
from niswarm.models import PlantKind, cf_ekf_model, imu_kalman_model, slot_pairs

from .scenario import EstimatorKind, LpsMode, Scenario, lps_surveyed_anchors, lps_uwb_mode

__all__ = ["ScenarioFmus", "build_estimator_fmu", "ekf_sizes", "scenario_requests", "build_scenario_fmus"]


@dataclass(frozen=True, slots=True)
class ScenarioFmus:
    """Built FMUs: the controller (None when the scenario names a third-party one), one
    plant FMU per plant kind the scenario uses without a third-party FMU, and the on-board
    estimator (``estimator.kind = "imu-kalman"``; None: none, or not built yet)."""

    controller: BuiltFmu | None
    plants: dict[PlantKind, BuiltFmu]
    estimator: BuiltFmu | None = None


def ekf_sizes(scenario: Scenario) -> tuple[int, int]:
    """The build-time sizes of the ``crazyflie-ekf`` FMU: (measurement slots, anchors) of the
    scenario's ``[lps]`` ranges (TWR: one slot per anchor; TDoA: one per anchor pair); without
    ranges one slot that never measures and one anchor: the filter runs on the IMU alone."""
    lps = scenario.lps
    if lps.mode is LpsMode.NONE:
        return 1, 1
    anchors = len(lps_surveyed_anchors(lps))
    a, _ = slot_pairs(anchors, lps_uwb_mode(lps.mode))
    return len(a), anchors


def build_estimator_fmu(scenario: Scenario, out_dir: Path, *, cache: bool = True) -> BuiltFmu | None:
    """The on-board estimator FMU (``imu_kalman``, ``imu_kalman_interval`` with
    ``estimator.prediction = "interval"``, or ``cf_ekf_m<M>_a<N>`` for
    ``crazyflie-ekf``: one variant per size, :func:`ekf_sizes`) when ``scenario`` has one,
    else None (FMI ``simulation.fmi``)."""
    kind = scenario.estimator.kind
    if kind is EstimatorKind.CRAZYFLIE_EKF:
        slots, anchors = ekf_sizes(scenario)
        return build_fmu(cf_ekf_model(slots=slots, anchors=anchors), out_dir, cache=cache,
                         fmi=scenario.simulation.fmi)
    if kind is not EstimatorKind.IMU_KALMAN:
        return None
    return build_fmu(imu_kalman_model(scenario.estimator.prediction), out_dir, cache=cache,
                     fmi=scenario.simulation.fmi)


def scenario_requests(scenario: Scenario) -> list[FmuRequest]:
    """The FMUs a validated ``scenario`` needs: its controller (unless third-party), then
    one plant per built-in plant kind in use, sorted by kind name."""
    step = scenario.simulation.integration_step
    ctrl = scenario.controller
    requests: list[FmuRequest] = []
    if ctrl.fmu is None and ctrl.transfer_function is not None:
        requests.append(controller_request(num=ctrl.transfer_function.num,
                                           den=ctrl.transfer_function.den, sigma=ctrl.sigma,
                                           integration_step=step))
    elif ctrl.fmu is None and ctrl.state_space is not None:
        ss = ctrl.state_space
        requests.append(controller_request(state_space=(ss.A, ss.B, ss.C, ss.D),
                                           sigma=ctrl.sigma, integration_step=step))
    plants = [a.plant if a.plant is not None else scenario.plant for a in scenario.agents]
    kinds = sorted({p.model for p in plants if p.fmu is None}, key=lambda k: k.value)
    return requests + [plant_request(kind, integration_step=step) for kind in kinds]


def build_scenario_fmus(scenario: Scenario, out_dir: Path, *, cache: bool = True) -> ScenarioFmus:
    """Build (into ``out_dir``) every FMU of ours that ``scenario`` needs, as FMI
    ``simulation.fmi`` (2 or 3) FMUs, taking unchanged ones from the per-user build cache
    unless ``cache`` is False.

    Raises:
        niswarm.fmus.FmuBuildError: when the C compiler or the packaging fails.
    """
    requests = scenario_requests(scenario)
    built = build_all(requests, out_dir, cache=cache, fmi=scenario.simulation.fmi)
    controller = next((b for r, b in zip(requests, built) if r.plant is None), None)
    plants = {r.plant: b for r, b in zip(requests, built) if r.plant is not None}
    return ScenarioFmus(controller, plants, build_estimator_fmu(scenario, out_dir, cache=cache))
