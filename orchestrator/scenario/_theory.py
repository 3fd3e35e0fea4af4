"""Scenario checks that need the theory core: SNI controller, Assumptions 1-3, and the
sampled-data stability of the loop at the scenario's communication step."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from functools import wraps
from typing import Any, TypeVar

import numpy as np

from niswarm.models import (
    MAX_CERTIFIED_DELAY,
    Assumption,
    DiscreteAgent,
    LTIError,
    NICondition,
    TheoryMemo,
    check_assumptions,
    check_sni,
    closed_loop_roots,
    delayed_spectral_radius,
    discrete_agent_spectral_radius,
    laplacians,
    largest_stable_delay,
    largest_stable_step,
    memo_call,
    sampled_spectral_radius,
)

from ._certify import CertifyError, agent_models, certify, latency_path, latency_steps
from ._format import Scenario
from ._graph import scenario_controller, scenario_topology

__all__ = ["theory_problems", "controller_problems", "assumption_problems", "stability_problems"]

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


def _controller(sc: Scenario, memo: TheoryMemo | None = None) -> Iterator[tuple[str, str]]:
    where = _controller_path(sc)
    try:
        n = scenario_controller(sc)
        report = memo_call(memo, check_sni, n)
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


def _assumptions(sc: Scenario, memo: TheoryMemo | None = None) -> Iterator[tuple[str, str]]:
    group_index = {g.name: k for k, g in enumerate(sc.groups)}
    try:
        report = memo_call(memo, check_assumptions, scenario_topology(sc))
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
def controller_problems(sc: Scenario, memo: TheoryMemo | None = None) -> list[tuple[str, str]]:
    """The SNI and N(0) < 0 problems of a valid ``[controller]`` (one of its two forms);
    ``memo``: the caller's plan's :class:`TheoryMemo` (None: computed here)."""
    return list(_controller(sc, memo))


@_quiet
def assumption_problems(sc: Scenario, memo: TheoryMemo | None = None) -> list[tuple[str, str]]:
    """Assumption 1-3 problems of a name-consistent graph (agents, groups, targets, graph)."""
    return list(_assumptions(sc, memo))


@_quiet
def stability_problems(sc: Scenario, *, pinned_modes_only: bool = False,
                       memo: TheoryMemo | None = None) -> list[tuple[str, str]]:
    """The certificate's verdict on a valid scenario, as (path, message): empty exactly
    when ``niswarm check`` says "all conditions hold" (both read :func:`certify`).

    Every loop of the certificate — the double integrator's, and each quadcopter axis'
    inner-loop model — sampled at ``communication_step`` with a zero-order hold, without
    and with the scenario's latency (:func:`latency_steps`), must have spectral radius < 1
    (and the continuous loops must be stable); otherwise the run diverges.

    ``pinned_modes_only``: leave out the zero modes of L_f (a group Assumption 1 finds
    unpinned: that is its problem), so the sampled loop's verdict on the other modes is
    still reported with the Assumption's problem.

    ``memo``: a :class:`~niswarm.models.TheoryMemo` of the caller's plan (a sweep's cases):
    the certificate of a system an earlier case certified is served from it.
    """
    h = sc.simulation.communication_step
    try:
        cert = None if pinned_modes_only else certify(sc, figures=False, memo=memo)
        if cert is not None and cert.ok:
            return []
        rho = None if cert is None else cert.decentralised_spectral_radius
        # One problem per field: the loop that binds hardest there (the smallest largest
        # stable latency; otherwise the first loop that fails there).
        worst: dict[str, tuple[int, str]] = {}
        for path, message, limit in _failures(sc, pinned_modes_only, rho, memo):
            if path not in worst or limit < worst[path][0]:
                worst[path] = (limit, message)
        first = {path: message for path, (_, message) in worst.items()}
        if not first and cert is not None:  # the certificate's own words
            first["simulation.communication_step"] = (
                f"the certificate says this run diverges: {'; '.join(cert.problems())} {_SEE}")
        return list(first.items())
    except (CertifyError, *_NUMERIC) as exc:
        return [("simulation.communication_step",
                 f"the sampled-data loop at h = {h:g} s cannot be evaluated: {exc}")]


_UNRANKED = 1 << 30  # a failure without a largest stable latency: the first one at its field wins
_SEE = "(see 'niswarm check'; --allow-unstable runs it anyway)"


def _discrete_failures(which: str, agent: DiscreteAgent, n: Any, sigma: float, eigenvalues: np.ndarray,
                       h: float, d: int, latency_path: str) -> Iterator[tuple[str, str, int]]:
    """The verdict with a model sampled at the communication step (the crazyflie's
    firmware loops): its loop without and with the latency."""
    radius = discrete_agent_spectral_radius(agent, n, sigma=sigma, eigenvalues=eigenvalues)
    if not (np.isfinite(radius) and radius < 1.0):
        yield ("simulation.communication_step",
               f"the certificate says this run diverges: {which}the sampled-data loop at h = {h:g} s "
               f"has spectral radius {radius:.6g} >= 1 {_SEE}", _UNRANKED)
        return
    if 0 < d <= MAX_CERTIFIED_DELAY:
        def radius_at(delay: int) -> float:
            return discrete_agent_spectral_radius(agent, n, sigma=sigma, eigenvalues=eigenvalues,
                                                  delay_steps=delay)
        delayed = radius_at(d)
        if not delayed < 1.0:
            largest_d = next((k - 1 for k in range(1, d) if not radius_at(k) < 1.0), d - 1)
            yield (latency_path,
                   f"the certificate says this run diverges: {which}the sampled-data loop at h = {h:g} s "
                   f"with a latency of {d} steps has spectral radius {delayed:.6g} >= 1; the largest "
                   f"stable latency is {largest_d} steps {_SEE}", largest_d)


def _link_latency_path(sc: Scenario) -> str:
    """Where the decentralised loop's largest link latency is set: the override that sets
    it, else the default link (``communication.link.latency_steps`` when given)."""
    comm = sc.communication
    largest = max([comm.link.latency_steps, *(comm.settings(o).latency_steps for o in comm.links)])
    for k, override in enumerate(comm.links):
        if "latency_steps" in override.model_fields_set and override.latency_steps == largest:
            return f"communication.links[{k}].latency_steps"
    given = "link" in comm.model_fields_set and "latency_steps" in comm.link.model_fields_set
    return "communication.link.latency_steps" if given else "communication.mode"


_DENSE_EIGVALS_MAX_AGENTS = 2048
"""Up to this many agents the failures are evaluated on numpy's dense ``eigvals`` of the whole
``L_f`` (the bits of every earlier message); the threshold of eta's dense solve and of each
group's dense ``eigvalsh`` (docs/theory.md)."""


def _loop_eigenvalues(sc: Scenario, memo: TheoryMemo | None = None) -> np.ndarray:
    """The eigenvalues of ``L_f`` the failed loop conditions are evaluated on: dense up to
    :data:`_DENSE_EIGVALS_MAX_AGENTS` agents; above it, when the groups form no cycle, each
    group's ``L_ii``'s from the Assumptions report (``L_f`` is block triangular: the same
    spectrum; banded above 2048 agents in a group) instead of the cubic dense ``eigvals``
    (minutes and 800 MB for 10,000 agents)."""
    topology = scenario_topology(sc)
    if len(topology.agents) > _DENSE_EIGVALS_MAX_AGENTS:
        report = memo_call(memo, check_assumptions, topology)
        if report.group_order is not None:
            return np.concatenate(report.group_eigenvalues)
    return np.linalg.eigvals(memo_call(memo, laplacians, topology).L_f.toarray())


def _failures(sc: Scenario, pinned_only: bool, rho: float | None,
              memo: TheoryMemo | None = None) -> Iterator[tuple[str, str, int]]:
    """One located problem per failed loop condition (the certificate's conditions on the
    double integrator and each agent model; SNI and Assumptions 1-3 are
    :func:`theory_problems`'), with the largest stable step or latency; ``rho``: the
    decentralised loop's spectral radius (None: base-station mode or not computed)."""
    h, sigma = sc.simulation.communication_step, sc.controller.sigma
    n = scenario_controller(sc)
    eigenvalues = _loop_eigenvalues(sc, memo)
    if pinned_only:
        scale = max(1.0, float(np.max(np.abs(eigenvalues), initial=0.0)))
        eigenvalues = eigenvalues[np.abs(eigenvalues) > 1e-9 * scale]
        if eigenvalues.size == 0:
            return
    d = latency_steps(sc)
    if rho is not None and not rho < 1.0:
        yield (_link_latency_path(sc),
               f"the certificate says this run diverges: the decentralised loop with the links' "
               f"latencies has spectral radius {rho:.6g} >= 1 {_SEE}", _UNRANKED)
    loops = [("", None), *((f"with the {label} inner-loop model ", model)
                           for label, model in agent_models(sc, memo))]
    for which, agent in loops:
        if isinstance(agent, DiscreteAgent):  # sampled at this step: no other step to suggest
            yield from _discrete_failures(which, agent, n, sigma, eigenvalues, h, d, latency_path(sc))
            continue
        slowest = max(float(np.max(closed_loop_roots(n, sigma=sigma, eigenvalue=lam, agent=agent).real))
                      for lam in eigenvalues)
        radius = sampled_spectral_radius(n, sigma=sigma, eigenvalues=eigenvalues, step=h, agent=agent)
        if not slowest < 0.0:
            yield ("controller.sigma", f"the certificate says this run diverges: {which}the "
                   f"continuous closed loop has a pole at Re s = {slowest:.6g} >= 0 {_SEE}", _UNRANKED)
        if not np.isfinite(radius):
            yield ("simulation.communication_step", f"the sampled-data loop {which}at h = "
                   f"{h:g} s cannot be evaluated (spectral radius not finite)", _UNRANKED)
        elif radius >= 1.0:
            largest = largest_stable_step(n, sigma=sigma, eigenvalues=eigenvalues, agent=agent)
            bound = ("" if largest is None else
                     f"; the largest stable communication_step is {largest:.6g} s")
            yield ("simulation.communication_step",
                   f"the certificate says this run diverges: {which}the sampled-data loop at "
                   f"h = {h:g} s has spectral radius {radius:.6g} >= 1{bound} {_SEE}", _UNRANKED)
        elif d > MAX_CERTIFIED_DELAY:
            yield (latency_path(sc),
                   f"the certificate evaluates latencies up to {MAX_CERTIFIED_DELAY} steps: a latency "
                   f"of {d} steps (measurement.delay_steps + radio.downlink.delay_steps) is not "
                   f"certified {_SEE}", _UNRANKED)
            return
        elif d and (delayed := delayed_spectral_radius(n, sigma=sigma, eigenvalues=eigenvalues, step=h,
                                                       delay_steps=d, agent=agent)) >= 1.0:
            largest_d = largest_stable_delay(n, sigma=sigma, eigenvalues=eigenvalues, step=h,
                                             max_delay=d, agent=agent)
            yield (latency_path(sc),
                   f"the certificate says this run diverges: {which}the sampled-data loop at "
                   f"h = {h:g} s with a latency of {d} steps (measurement.delay_steps + "
                   f"radio.downlink.delay_steps) has spectral radius {delayed:.6g} >= 1; the "
                   f"largest stable latency is {largest_d} steps {_SEE}", largest_d)
