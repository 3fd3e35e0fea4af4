"""The RK4 step against each built-in plant's stability limit (``simulation.integration_step``).

Every ODE plant FMU integrates with fixed-step RK4 at ``integration_step``; past the limit
of :func:`niswarm.models.rk4_stability_step` (the plant's fastest mode at its start state
times the step leaves RK4's stability region) the integration diverges and the run fails
with a non-finite state.  The ``crazyflie`` plant's step is its firmware tick (its own
check holds it at 1 ms); a third-party FMU integrates itself.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

from niswarm.models import ContinuousModel, PlantKind, plant_parameter_problems, plant_spec, rk4_stability_step

from ._format import Scenario

__all__ = ["integration_step_problems"]


@functools.cache
def _model(kind: PlantKind) -> ContinuousModel:
    """Plant ``kind``'s model, built once (a sweep over a plant parameter checks many
    parameter sets of one model; building it is most of a check's cost)."""
    return plant_spec(kind).model()


@functools.lru_cache(maxsize=64)
def _limit(kind: PlantKind, overrides: tuple[tuple[str, float], ...]) -> float:
    """The RK4 stability limit [s] of plant ``kind`` with parameter ``overrides``."""
    return rk4_stability_step(_model(kind), dict(overrides))


def integration_step_problems(sc: Scenario) -> Iterator[tuple[str, str]]:
    """One problem per plant whose RK4 stability limit the integration step exceeds."""
    h = sc.simulation.integration_step
    plants = [("plant", sc.plant)] + [(f"agents[{k}].plant", a.plant) for k, a in enumerate(sc.agents)
                                      if a.plant is not None]
    seen: set[tuple[PlantKind, tuple[tuple[str, float], ...]]] = set()
    for where, plant in plants:
        if plant.fmu is not None or plant.model is PlantKind.CRAZYFLIE:
            continue
        key = (plant.model, tuple(sorted(plant.parameters.items())))
        if key in seen or plant_parameter_problems(plant.model, plant.parameters):
            continue  # reported once / invalid parameters are their own problem
        seen.add(key)
        try:
            limit = _limit(*key)
        except (ArithmeticError, ValueError):
            continue  # no finite linearisation: nothing to compare with
        if h > limit:
            yield ("simulation.integration_step",
                   f"{h:g} s is beyond the RK4 stability limit of {where} ({plant.model.value}): "
                   f"{limit:.4g} s (its fastest mode at the start state times the step leaves "
                   f"RK4's stability region, e.g. h |λ| <= 2.785 for a real mode), so the "
                   f"integration diverges; use integration_step <= {limit:.4g} s "
                   f"(accuracy per step: docs/quadcopter.md#the-rk4-step)")
