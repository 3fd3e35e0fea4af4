"""The stability map: the certificate's sampled-data spectral radius over sigma x h.

From the theory only (``niswarm.models.spectral_radius_map``, the same mode matrices as
``niswarm check``), no FMUs: the scenario's N(s) and the eigenvalues of its graph's
diagonal blocks (or of the whole L_f when the groups cycle), as the certificate does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from niswarm.models import (
    TheoryMemo,
    check_assumptions,
    laplacians,
    memo_call,
    spectral_radius_map,
)

from ..scenario import Scenario, scenario_controller, scenario_topology

__all__ = ["StabilityMap", "scenario_spectral_radius", "stability_map"]


@dataclass(frozen=True, slots=True)
class StabilityMap:
    """``radius[i, j]`` at ``sigmas[i]`` and ``steps[j]`` [s]; < 1 is stable."""

    sigmas: NDArray[np.float64]
    steps: NDArray[np.float64]
    radius: NDArray[np.float64]

    @property
    def stable(self) -> NDArray[np.bool_]:
        return self.radius < 1.0


def _mode_eigenvalues(scenario: Scenario,
                      memo: TheoryMemo | None = None) -> NDArray[np.complex128] | NDArray[np.float64]:
    """The whole L_f's eigenvalues when the groups cycle, else each group's L_ii's (the
    ``eigvalsh`` of each diagonal block Assumption 1's check computed, in group order)."""
    topology = scenario_topology(scenario)
    report = memo_call(memo, check_assumptions, topology)  # each L_ii's eigenvalues (banded above 2048 agents)
    if report.group_order is None:
        return np.linalg.eigvals(memo_call(memo, laplacians, topology).L_f.toarray())
    return np.concatenate(report.group_eigenvalues)


def scenario_spectral_radius(scenario: Scenario, memo: TheoryMemo | None = None) -> float | None:
    """The certificate's sampled-data spectral radius at the scenario's own sigma and
    step (None when N(s) is too ill-conditioned to compute it); ``memo``: a
    :class:`~niswarm.models.TheoryMemo` of the caller's plan (a system an earlier case had
    is not computed again)."""
    try:
        smap = stability_map(scenario, sigmas=[scenario.controller.sigma],
                             steps=[scenario.simulation.communication_step], memo=memo)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError, OverflowError):
        return None
    value = float(smap.radius[0, 0])
    return value if np.isfinite(value) else None


def stability_map(scenario: Scenario, *, sigmas: ArrayLike, steps: ArrayLike,
                  memo: TheoryMemo | None = None) -> StabilityMap:
    """The sampled-data spectral radius of ``scenario``'s loop for every (sigma, step).

    Args:
        scenario: a validated scenario (its N(s) and graph; its own sigma and step unused).
        sigmas: gains, shape (S,), each > 0.
        steps: communication steps [s], shape (H,), each > 0.
        memo: a :class:`~niswarm.models.TheoryMemo` (the graph's eigenvalues and the map
            of inputs computed before are served from it).

    Returns:
        A :class:`StabilityMap` with ``radius`` of shape (S, H).
    """
    s = np.asarray(sigmas, dtype=float).ravel()
    h = np.asarray(steps, dtype=float).ravel()
    radius = memo_call(memo, spectral_radius_map, scenario_controller(scenario), sigmas=s, steps=h,
                       eigenvalues=_mode_eigenvalues(scenario, memo))
    return StabilityMap(s, h, radius)
