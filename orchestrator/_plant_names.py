"""Parameter names of the built-in plant models (for validating scenario overrides)."""

from __future__ import annotations

from niswarm.models import double_integrator_model, quadcopter_model

from ._scenario import PlantKind

__all__ = ["plant_parameter_names"]


def plant_parameter_names(kind: PlantKind) -> frozenset[str]:
    """FMU parameter names of our ``kind`` plant (e.g. ``mass``, ``init_pos.x``)."""
    model = {PlantKind.QUADCOPTER: quadcopter_model,
             PlantKind.DOUBLE_INTEGRATOR: double_integrator_model}[kind]()
    return frozenset(v.name for v in model.parameters)
