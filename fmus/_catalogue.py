"""Which FMUs to build: the defaults, a built-in plant, or a controller for any N(s).

A :class:`FmuRequest` pairs a model with its integration step; :func:`build_all` builds
a list of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from niswarm.models import (
    ContinuousModel,
    LinearModel,
    PlantKind,
    TransferFunction,
    controller_model,
    plant_spec,
    realise,
)

from ._build import BuiltFmu, build_fmu

__all__ = ["FmuRequest", "DEFAULT_SIGMA", "DEFAULT_TRANSFER_FUNCTION", "default_requests",
           "plant_request", "controller_request", "build_all"]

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
    ss = realise(TransferFunction(tuple(num), tuple(den)))
    return controller_model(ss.A, ss.B, ss.C, ss.D, sigma=sigma)


def default_requests(*, integration_step: float = 1e-3) -> list[FmuRequest]:
    """Paper controller (sigma = 20), double integrator and quadcopter."""
    num, den = DEFAULT_TRANSFER_FUNCTION
    return [controller_request(num=num, den=den, sigma=DEFAULT_SIGMA,
                               integration_step=integration_step),
            FmuRequest(plant_spec(PlantKind.DOUBLE_INTEGRATOR).model(), integration_step),
            FmuRequest(plant_spec(PlantKind.QUADCOPTER).model(), integration_step)]


def plant_request(kind: PlantKind, *, integration_step: float = 1e-3) -> FmuRequest:
    """The FMU of the built-in plant ``kind`` (from the plant catalogue)."""
    return FmuRequest(plant_spec(kind).model(), integration_step, PlantKind(kind))


def controller_request(*, num: Sequence[float] | None = None, den: Sequence[float] | None = None,
                       state_space: tuple[Sequence, Sequence, Sequence, Sequence] | None = None,
                       sigma: float, integration_step: float = 1e-3) -> FmuRequest:
    """The SNI controller FMU for N(s) given as ``num``/``den`` (highest power first) or as
    ``state_space = (A, B, C, D)``, with gain ``sigma``."""
    if state_space is not None:
        A, B, C, D = state_space
        return FmuRequest(controller_model(A, B, C, D, sigma=sigma), integration_step)
    if num is None or den is None:
        raise ValueError("controller_request needs 'num' and 'den', or 'state_space'")
    return FmuRequest(_controller_from_tf(num, den, sigma), integration_step)


def build_all(requests: Sequence[FmuRequest], out_dir: Path, *, cache: bool = True,
              fmi: int = 2) -> list[BuiltFmu]:
    """Build every request into ``out_dir`` as FMI ``fmi`` (2 or 3) FMUs (through the build
    cache unless ``cache`` is False; see :func:`build_fmu`)."""
    return [build_fmu(r.model, out_dir, integration_step=r.integration_step, cache=cache, fmi=fmi)
            for r in requests]
