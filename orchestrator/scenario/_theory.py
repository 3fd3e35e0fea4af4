"""Scenario checks that need the theory core: SNI controller, Assumptions 1-3, and the
sampled-data stability of the loop at the scenario's communication step."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from functools import wraps
from typing import Any, TypeVar

import numpy as np

from niswarm.models import (
    Assumption,
    DiscreteAgent,
    LTIError,
    NICondition,
    check_assumptions,
    check_sni,
    discrete_agent_spectral_radius,
    laplacians,
    largest_stable_step,
    sampled_spectral_radius,
)

from ._certify import agent_models
from ._format import Scenario
from ._graph import scenario_controller, scenario_topology

__all__ = ["theory_problems", "stability_problems"]

# What the theory core raises on numbers it cannot work with (ill-conditioned N(s),
# weights near the float limits): reported as a located problem, never a traceback.
_NUMERIC = (ArithmeticError, ValueError, np.linalg.LinAlgError)


_F = TypeVar("_F", bound=Callable[..., Any])


def _quiet(fn: _F) -> _F:
    """Run ``fn`` without numpy's overflow warnings on stderr: a number the theory
    cannot use is reported as a problem, not as a warning."""
    @wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            return fn(*args, **kwargs)
    return wrapper  # type: ignore[return-value]


def _controller_path(sc: Scenario) -> str:
    return ("controller.transfer_function" if sc.controller.transfer_function
            else "controller.state_space")


def _controller(sc: Scenario) -> Iterator[tuple[str, str]]:
    where = _controller_path(sc)
    try:
        n = scenario_controller(sc)
        report = check_sni(n)
    except LTIError as exc:
        yield where, str(exc)
        return
    except _NUMERIC as exc:
        yield where, f"N(s) cannot be checked with these coefficients: {exc}"
        return
    for failure in report.failures:
        if failure.condition is NICondition.DC_GAIN_NOT_NEGATIVE:
            yield where, (f"N(0) < 0 fails: {failure.message} (Theorem 2 needs an SNI "
                          "N(s) with N(0) < 0)" if report.sni else failure.message)
        else:
            yield where, f"N(s) is not strictly negative imaginary: {failure.message}"


def _assumptions(sc: Scenario) -> Iterator[tuple[str, str]]:
    group_index = {g.name: k for k, g in enumerate(sc.groups)}
    try:
        report = check_assumptions(scenario_topology(sc))
    except _NUMERIC as exc:
        yield "graph", f"the graph cannot be checked with these weights: {exc}"
        return
    for result in report.results:
        if result.ok:
            continue
        if result.assumption is Assumption.CONNECTED_AND_PINNED:
            yield f"groups[{group_index[result.subject]}]", f"Assumption 1: {result.message}"
        else:
            yield "graph.links", f"Assumption {result.assumption.value}: {result.message}"


@_quiet
def theory_problems(sc: Scenario) -> list[tuple[str, str]]:
    """SNI and Assumption 1-3 problems of a name-consistent scenario, as (path, message)."""
    return [*_controller(sc), *_assumptions(sc)]  # lists: evaluated inside _quiet


@_quiet
def stability_problems(sc: Scenario) -> list[tuple[str, str]]:
    """The certificate's sampled-data check of a valid scenario, as (path, message).

    The loop of every mode (eigenvalue of L_f) sampled at ``communication_step`` with a
    zero-order hold must have spectral radius < 1 (what ``niswarm check`` prints as
    "sampled data"); otherwise the run diverges.  For quadcopter plants the loop with each
    axis' inner-loop model (``niswarm check``'s "agent model" lines) must be stable too;
    the latency is not part of this check (as for the double integrator).
    """
    h, sigma = sc.simulation.communication_step, sc.controller.sigma
    try:
        n = scenario_controller(sc)
        eigenvalues = np.linalg.eigvals(laplacians(scenario_topology(sc)).L_f.toarray())
        radius = sampled_spectral_radius(n, sigma=sigma, eigenvalues=eigenvalues, step=h)
        if not np.isfinite(radius):
            return [("simulation.communication_step",
                     f"the sampled-data loop at h = {h:g} s cannot be evaluated (spectral "
                     "radius not finite)")]
        if radius < 1.0:
            return _agent_problems(sc, n, eigenvalues)
        largest = largest_stable_step(n, sigma=sigma, eigenvalues=eigenvalues)
    except _NUMERIC as exc:
        return [("simulation.communication_step",
                 f"the sampled-data loop at h = {h:g} s cannot be evaluated: {exc}")]
    bound = ("" if largest is None else
             f"; the largest stable communication_step is {largest:.6g} s")
    return [("simulation.communication_step",
             f"the certificate says this run diverges: the sampled-data loop at h = {h:g} s "
             f"has spectral radius {radius:.6g} >= 1{bound} (see 'niswarm check'; "
             "--allow-unstable runs it anyway)")]


def _agent_problems(sc: Scenario, n: Any, eigenvalues: np.ndarray) -> list[tuple[str, str]]:
    """The same check with the quadcopter plants' linear agent models (per axis)."""
    h, sigma = sc.simulation.communication_step, sc.controller.sigma
    out = []
    for label, agent in agent_models(sc):
        if isinstance(agent, DiscreteAgent):  # sampled at this step: no other step to suggest
            radius = discrete_agent_spectral_radius(agent, n, sigma=sigma, eigenvalues=eigenvalues)
            largest = None
        else:
            radius = sampled_spectral_radius(n, sigma=sigma, eigenvalues=eigenvalues, step=h,
                                             agent=agent)
        if np.isfinite(radius) and radius < 1.0:
            continue
        if not isinstance(agent, DiscreteAgent):
            largest = largest_stable_step(n, sigma=sigma, eigenvalues=eigenvalues, agent=agent)
        bound = ("" if largest is None else
                 f"; the largest stable communication_step is {largest:.6g} s")
        out.append(("simulation.communication_step",
                    f"the certificate says this run diverges: with the {label} inner-loop "
                    f"model the sampled-data loop at h = {h:g} s has spectral radius "
                    f"{radius:.6g} >= 1{bound} (see 'niswarm check'; --allow-unstable runs "
                    "it anyway)"))
    return out
