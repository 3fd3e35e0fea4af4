"""Shared helpers for the radio tests (uplink, command link, peer links): walking a link's
delivered values point by point against the messages it was sent; Exp 1 variants hovering
in a fixed square, and the latency margin of their sampled loop against co-simulation."""

from __future__ import annotations

import tomllib
from collections.abc import Callable

import numpy as np
import pytest
from run_helpers import SCENARIOS

from niswarm.models import delayed_spectral_radius, diagonal_blocks, largest_stable_delay
from niswarm.orchestrator import PlantKind, loads_scenario, run_scenario
from niswarm.orchestrator.scenario import scenario_realisation, scenario_topology


def hold_runs(delivered: np.ndarray, fresh: np.ndarray, *, initial: np.ndarray | None = None,
              start: int = 1, unambiguous: bool = False, atol: float = 1e-12) -> tuple[int, int]:
    """Walk one link from point ``start`` on: at each point the link either delivered its
    fresh message (``fresh[k]``) or held exactly the value it delivered before
    (``delivered[k - 1]``; ``initial`` before point 0).  Asserts that, and returns
    (points held, the longest run of consecutive holds).

    Args:
        delivered, fresh: (n, 3) what the receiver used and what was sent for it.
        unambiguous: also assert that a fresh value differs from the held one (so the two
            cases cannot be confused).
    """
    held = burst = longest = 0
    for k in range(start, delivered.shape[0]):
        before = delivered[k - 1] if k else (np.zeros(3) if initial is None else initial)
        if np.allclose(delivered[k], fresh[k], rtol=0, atol=atol):
            burst = 0
            if unambiguous:
                assert not np.allclose(before, fresh[k], rtol=0, atol=atol), k
        else:  # lost: exactly the previous value is held
            np.testing.assert_allclose(delivered[k], before, rtol=0, atol=atol)
            held, burst = held + 1, burst + 1
            longest = max(longest, burst)
    return held, longest


def exp1_data(**sections: dict) -> dict:
    """``scenarios/exp1.toml`` as a dict, ``sections`` replacing its top-level tables."""
    data = tomllib.loads((SCENARIOS / "exp1.toml").read_text())
    data.update(sections)
    return data


def run_di(data: dict):  # noqa: ANN201
    """``data`` run on double integrators (an unstable certificate allowed); it must complete."""
    result = run_scenario(loads_scenario(data, allow_unstable=True), plant=PlantKind.DOUBLE_INTEGRATOR,
                          allow_unstable=True)
    assert result.completed, result.status
    return result


def hover_square(data: dict, duration: float) -> dict:
    """``data`` (changed in place) for ``duration`` s: a static target at (0, 0, 1) m and the
    four agents holding a constant square of offsets 1 m along ±x and ±y around it."""
    data["simulation"]["duration"] = duration
    data["targets"][0]["trajectory"] = {"kind": "static", "position": [0.0, 0.0, 1.0]}
    data["groups"][0]["formation"] = {"kind": "constant", "offsets": [
        [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]}
    return data


def sampled_loop(data: dict) -> dict:
    """The certificate's sampled loop of ``data`` (an unstable one allowed), as the keyword
    arguments of the spectral-radius functions: controller, sigma, eigenvalues, step."""
    sc = loads_scenario(data, allow_unstable=True).scenario
    eigs = np.concatenate([np.linalg.eigvals(b) for b in diagonal_blocks(scenario_topology(sc))])
    return {"controller": scenario_realisation(sc), "sigma": sc.controller.sigma, "eigenvalues": eigs,
            "step": sc.simulation.communication_step}


def assert_latency_margin(hover: Callable[[int], dict], loop: dict, d_max: int) -> None:
    """The largest stable latency of ``loop`` is ``d_max`` steps, and the co-simulated
    ``hover(d)`` (double integrators, latency d) at d_max and d_max + 1 decays / grows at
    log rho per step: the envelope of the error per 5 s window from t = 10 s (fast modes
    gone), its median rate within 5 % of rho's (measured -2.3e-3 vs -2.34e-3 at d = 9 and
    2.81e-4 vs 2.84e-4 at d = 10 on Exp 1)."""
    assert largest_stable_delay(**loop) == d_max
    for d in (d_max, d_max + 1):
        rho = delayed_spectral_radius(**loop, delay_steps=d)
        e = np.abs(run_di(hover(d)).recording.e).max(axis=(1, 2))
        env = np.array([e[k:k + 500].max() for k in range(1000, 6000, 500)])
        rate = np.median(np.diff(np.log(env))) / 500  # per communication step
        assert rate == pytest.approx(np.log(rho), rel=0.05), d
        assert (rate < 0) == (d == d_max)
