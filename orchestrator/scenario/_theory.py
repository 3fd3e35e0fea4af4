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
    Certificate,
    LTIError,
    NICondition,
    check_assumptions,
    check_sni,
    laplacians,
    largest_stable_delay,
    largest_stable_step,
)

from ._certify import CertifyError, agent_models, certify, latency_path, latency_steps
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
    """The certificate's verdict on a valid scenario, as (path, message): empty exactly
    when ``niswarm check`` says "all conditions hold" (both read :func:`certify`).

    Every loop of the certificate — the double integrator's, and each quadcopter axis'
    inner-loop model — sampled at ``communication_step`` with a zero-order hold, without
    and with the scenario's latency (:func:`latency_steps`), must have spectral radius < 1
    (and the agent models' continuous loops must be stable); otherwise the run diverges.
    """
    h = sc.simulation.communication_step
    try:
        cert = certify(sc, figures=False)
        if cert.ok:
            return []
        first: dict[str, str] = {}  # one problem per field: the first loop that fails there
        for path, message in _failures(sc, cert):
            first.setdefault(path, message)
        return list(first.items())
    except (CertifyError, *_NUMERIC) as exc:
        return [("simulation.communication_step",
                 f"the sampled-data loop at h = {h:g} s cannot be evaluated: {exc}")]


_SEE = "(see 'niswarm check'; --allow-unstable runs it anyway)"


def _failures(sc: Scenario, cert: Certificate) -> Iterator[tuple[str, str]]:
    """One located problem per failed condition of ``cert`` (SNI and Assumptions 1-3 are
    :func:`theory_problems`'), with the largest stable step or latency."""
    h, sigma = sc.simulation.communication_step, sc.controller.sigma
    n = scenario_controller(sc)
    eigenvalues = np.linalg.eigvals(laplacians(scenario_topology(sc)).L_f.toarray())
    d = latency_steps(sc)
    loops: list[tuple[str, Any, bool, bool, float, float, bool]] = [
        ("", None, cert.continuous_stable, cert.sampled.stable, cert.sampled.spectral_radius,
         cert.delayed_spectral_radius, cert.latency_stable)]
    models = dict(agent_models(sc))
    loops += [(f"with the {a.label} inner-loop model ", models[a.label],
               all(g.stable for g in a.groups), a.sampled.stable, a.sampled.spectral_radius,
               a.delayed_spectral_radius, a.delayed_spectral_radius < 1.0) for a in cert.agents]
    for which, agent, continuous, sampled, radius, delayed, latency_ok in loops:
        if not continuous:
            yield ("controller.sigma", f"the certificate says this run diverges: {which}the "
                   f"continuous closed loop has a pole in Re s >= 0 {_SEE}")
        if not np.isfinite(radius):
            yield ("simulation.communication_step", f"the sampled-data loop {which}at h = "
                   f"{h:g} s cannot be evaluated (spectral radius not finite)")
        elif not sampled:
            largest = largest_stable_step(n, sigma=sigma, eigenvalues=eigenvalues, agent=agent)
            bound = ("" if largest is None else
                     f"; the largest stable communication_step is {largest:.6g} s")
            yield ("simulation.communication_step",
                   f"the certificate says this run diverges: {which}the sampled-data loop at "
                   f"h = {h:g} s has spectral radius {radius:.6g} >= 1{bound} {_SEE}")
        elif not latency_ok:
            largest_d = largest_stable_delay(n, sigma=sigma, eigenvalues=eigenvalues, step=h,
                                             max_delay=d, agent=agent)
            yield (latency_path(sc),
                   f"the certificate says this run diverges: {which}the sampled-data loop at "
                   f"h = {h:g} s with a latency of {d} steps (measurement.delay_steps + "
                   f"radio.downlink.delay_steps) has spectral radius {delayed:.6g} >= 1; the "
                   f"largest stable latency is {largest_d} steps {_SEE}")
