"""Which FMUs a run needs: the defaults, or those of a scenario.

A :class:`FmuRequest` pairs a model with its integration step; :func:`build_all` builds
a list of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from niswarm.models._controller import controller_model
from niswarm.models._double_integrator import double_integrator_model
from niswarm.models._quadcopter import quadcopter_model
from niswarm.models._linear import LinearModel
from niswarm.models._spec import ContinuousModel

from ._build import BuiltFmu, build_fmu

if TYPE_CHECKING:  # the orchestrator imports niswarm.fmus: import its records lazily
    from niswarm.orchestrator._scenario import PlantKind, Scenario

__all__ = ["FmuRequest", "DEFAULT_SIGMA", "DEFAULT_TRANSFER_FUNCTION", "default_requests",
           "scenario_requests", "build_all"]

DEFAULT_SIGMA = 20.0
# The paper's N(s) = -(s + 1) / (s + 10), coefficients highest power first.
DEFAULT_TRANSFER_FUNCTION = ((-1.0, -1.0), (1.0, 10.0))


@dataclass(frozen=True, slots=True)
class FmuRequest:
    """One FMU to build: ``model`` with RK4 sub-step ``integration_step`` [s]; ``plant``
    is the scenario's plant kind it serves (None for the controller and the defaults)."""

    model: ContinuousModel | LinearModel
    integration_step: float = 1e-3
    plant: PlantKind | None = None


def _controller_from_tf(num: Sequence[float], den: Sequence[float], sigma: float) -> LinearModel:
    from niswarm.models._tf import TransferFunction, realise

    ss = realise(TransferFunction(tuple(num), tuple(den)))
    return controller_model(ss.A, ss.B, ss.C, ss.D, sigma=sigma)


def default_requests(*, integration_step: float = 1e-3) -> list[FmuRequest]:
    """Paper controller (sigma = 20), double integrator and quadcopter."""
    num, den = DEFAULT_TRANSFER_FUNCTION
    models: list[ContinuousModel | LinearModel] = [
        _controller_from_tf(num, den, DEFAULT_SIGMA), double_integrator_model(), quadcopter_model()]
    return [FmuRequest(m, integration_step) for m in models]


def _plant_model(kind: PlantKind) -> ContinuousModel:
    from niswarm.orchestrator._scenario import PlantKind

    return {PlantKind.DOUBLE_INTEGRATOR: double_integrator_model,
            PlantKind.QUADCOPTER: quadcopter_model}[kind]()


def scenario_requests(scenario: Scenario) -> list[FmuRequest]:
    """The FMUs a validated scenario needs (third-party FMU overrides are not built)."""
    step = scenario.simulation.integration_step
    ctrl = scenario.controller
    models: list[ContinuousModel | LinearModel] = []
    if ctrl.fmu is None and ctrl.transfer_function is not None:
        models.append(_controller_from_tf(ctrl.transfer_function.num,
                                          ctrl.transfer_function.den, ctrl.sigma))
    elif ctrl.fmu is None and ctrl.state_space is not None:
        ss = ctrl.state_space
        models.append(controller_model(ss.A, ss.B, ss.C, ss.D, sigma=ctrl.sigma))
    plants = [a.plant if a.plant is not None else scenario.plant for a in scenario.agents]
    kinds = sorted({p.model for p in plants if p.fmu is None}, key=lambda k: k.value)
    return ([FmuRequest(m, step) for m in models]
            + [FmuRequest(_plant_model(kind), step, kind) for kind in kinds])


def build_all(requests: Sequence[FmuRequest], out_dir: Path) -> list[BuiltFmu]:
    """Build every request into ``out_dir``."""
    return [build_fmu(r.model, out_dir, integration_step=r.integration_step) for r in requests]
