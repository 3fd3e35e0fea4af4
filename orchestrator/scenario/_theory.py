"""Scenario checks that need the theory core: SNI controller, Assumptions 1-3."""

from __future__ import annotations

from collections.abc import Iterator

from niswarm.models import Assumption, LTIError, check_assumptions, check_sni

from ._format import Scenario
from ._graph import scenario_controller, scenario_topology

__all__ = ["theory_problems"]


def _controller(sc: Scenario) -> Iterator[tuple[str, str]]:
    where = ("controller.transfer_function" if sc.controller.transfer_function
             else "controller.state_space")
    try:
        n = scenario_controller(sc)
    except LTIError as exc:
        yield where, str(exc)
        return
    for failure in check_sni(n).failures:
        yield where, f"N(s) is not strictly negative imaginary: {failure.message}"


def _assumptions(sc: Scenario) -> Iterator[tuple[str, str]]:
    group_index = {g.name: k for k, g in enumerate(sc.groups)}
    for result in check_assumptions(scenario_topology(sc)).results:
        if result.ok:
            continue
        if result.assumption is Assumption.CONNECTED_AND_PINNED:
            yield f"groups[{group_index[result.subject]}]", f"Assumption 1: {result.message}"
        else:
            yield "graph.links", f"Assumption {result.assumption.value}: {result.message}"


def theory_problems(sc: Scenario) -> list[tuple[str, str]]:
    """SNI and Assumption 1-3 problems of a name-consistent scenario, as (path, message)."""
    return [*_controller(sc), *_assumptions(sc)]
