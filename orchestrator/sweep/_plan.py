"""Validating a sweep's cases, and the keys and records of the FMUs they share.

Every case's table goes through the scenario validator; all problems of all cases are
raised together, each naming its case and axis values (a problem shared by many cases
is reported once with their indices).  FMU requests are keyed by their build input (model
name, variables with start values, integration step, plant kind); ``_prepare.py`` builds
each distinct one once into ``<out>/fmus/<key>/``, addressed by its file's sha256 from then on.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import OrderedDict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from niswarm.fmus import FmuRequest
from niswarm.models import TheoryMemo

from ..scenario import LoadedScenario, Problem, ScenarioError, TomlLineIndex, loads_scenario
from ._cases import Case
from ._load import LoadedSweep, SweepError
from ._worker import FmuRef

__all__ = ["CaseFmus", "CaseProblems", "CaseValidator", "FmuStore", "iter_validated",
           "request_key", "table_key", "validate_cases"]

_SHOWN_CASES = 8
_CACHED_TABLES = 256


def _problem(loaded: LoadedSweep, cases: Sequence[Case], count: int, path: str,
             message: str) -> Problem:
    indices = ", ".join(str(c.index) for c in cases[:_SHOWN_CASES])
    more = f", ... ({count} cases)" if count > _SHOWN_CASES else ""
    which = (f"case {cases[0].index}: {cases[0].label}" if count == 1
             else f"cases {indices}{more}; first: {cases[0].label}")
    return Problem(str(loaded.source), path, f"{message} [{which}]", _sweep_line(loaded, path))


@dataclass(slots=True)
class CaseProblems:
    """The problems of a sweep's cases as they are found: each distinct ``(path,
    message)`` once, with how many cases have it and the first few of them (memory does
    not grow with the number of cases)."""

    loaded: LoadedSweep
    _found: dict[tuple[str, str], tuple[list[Case], list[int]]] = field(default_factory=dict)

    def add(self, case: Case, path: str, message: str) -> None:
        """Note that ``case`` has the problem ``message`` at scenario field ``path``."""
        shown, count = self._found.setdefault((path, message), ([], [0]))
        if len(shown) < _SHOWN_CASES:
            shown.append(case)
        count[0] += 1

    def __bool__(self) -> bool:
        return bool(self._found)

    def raise_if_any(self) -> None:
        """Raises:
            SweepError: every problem noted, each with its cases and sweep-file line."""
        if self._found:
            raise SweepError([_problem(self.loaded, cases, count[0], path, msg)
                              for (path, msg), (cases, count) in self._found.items()])


class CaseValidator:
    """Validates case tables with the scenario validator; a table seen before apart from
    its ``seed`` (a Monte Carlo over seeds) reuses that verdict with the new seed, which
    no scenario check reads (the record is then the one validation would give).

    The one memo of a sweep's distinct tables (least recently used, the last 256): besides
    the verdict it keeps what a caller derives from a table once (:meth:`derived`,
    :meth:`remember`: the plan's FMU set and certificate radius), dropped with the table.
    Distinct tables share the theory they have in common through ``memo`` (a
    :class:`~niswarm.models.TheoryMemo`, the plan's; None: one of this validator's own):
    the SNI test of one N(s), the Assumptions of one graph, the certificate of one system
    (a σ sweep checks its graph once).
    """

    def __init__(self, loaded: LoadedSweep, memo: TheoryMemo | None = None) -> None:
        self._loaded = loaded
        self.memo = TheoryMemo() if memo is None else memo
        self._seen: OrderedDict[str, list[Any]] = OrderedDict()  # key -> [loaded, derived]

    def __call__(self, case: Case) -> tuple[LoadedScenario | None, list[tuple[str, str]]]:
        """The case's validated scenario (None when invalid) and its problems."""
        return self.validate(case, table_key(case))

    def validate(self, case: Case, key: str) -> tuple[LoadedScenario | None, list[tuple[str, str]]]:
        """Like calling the validator, with the case's :func:`table_key` given."""
        errors = list(case.path_errors)
        seed = case.scenario.get("seed", 0)
        seen = self._seen.get(key)
        if seen is not None and not errors and type(seed) is int and seed >= 0:
            self._seen.move_to_end(key)
            first: LoadedScenario = seen[0]
            return LoadedScenario(first.scenario.model_copy(update={"seed": seed}), first.source,
                                  first.text), []
        base = self._loaded.base_source
        try:
            found = loads_scenario(case.scenario, base_dir=base.parent, file=base.name,
                                   allow_unstable=True, memo=self.memo)  # rows record divergence
        except ScenarioError as exc:
            return None, errors + [(p.path, p.message) for p in exc.problems]
        if errors:
            return None, errors
        self._seen[key] = [found, None]
        if len(self._seen) > _CACHED_TABLES:
            self._seen.popitem(last=False)
        return found, []

    def derived(self, key: str) -> Any:
        """What :meth:`remember` kept for table ``key`` (None: nothing, or forgotten)."""
        seen = self._seen.get(key)
        return None if seen is None else seen[1]

    def remember(self, key: str, value: Any) -> Any:
        """Keep ``value`` with table ``key`` (validated just before) and return it."""
        if key in self._seen:
            self._seen[key][1] = value
        return value

    def __len__(self) -> int:
        """The number of distinct tables remembered (at most 256)."""
        return len(self._seen)


def table_key(case: Case) -> str:
    """The case's table apart from its ``seed``, as canonical JSON (what its validation,
    FMUs and certificate depend on)."""
    return json.dumps({k: v for k, v in case.scenario.items() if k != "seed"},
                      sort_keys=True, default=repr)


def iter_validated(loaded: LoadedSweep, cases: Iterable[Case],
                   problems: CaseProblems) -> Iterator[tuple[Case, LoadedScenario | None]]:
    """Each case with its validated scenario (None when invalid), as they come; the
    problems go into ``problems``."""
    validate = CaseValidator(loaded)
    for case in cases:
        scenario, found = validate(case)
        for path, message in found:
            problems.add(case, path, message)
        yield case, scenario


def _related(field: str, setting: str) -> bool:
    """Whether scenario ``field`` (a problem's path) is what ``setting`` (an axis or
    override path) sets, inside it, or holds it."""
    return any(a == b or a.startswith(b + ".") or a.startswith(b + "[")
               for a, b in ((field, setting), (setting, field)))


def _sweep_line(loaded: LoadedSweep, path: str) -> int | None:
    """The sweep file's line of the axis (its ``path`` key) or override that sets the
    scenario field ``path`` of a case's problem (None: the base scenario's own field)."""
    lines = TomlLineIndex(loaded.text)
    for k, axis in enumerate(loaded.spec.axes):
        if _related(path, axis.path):
            return lines.line_of(f"axes[{k}].path")
    for key in loaded.spec.overrides:
        if _related(path, key):
            return _override_line(loaded.text, path) or _override_line(loaded.text, key)
    return None


def _override_line(text: str, key: str) -> int | None:
    """The line of ``key = ...`` in the sweep's ``[overrides]``: a quoted dotted key, a
    bare dotted key (``controller.sigma = 5``, which TOML reads as a table) or its first
    part, or ``key`` inside an inline ``overrides = {...}``."""
    pattern = re.compile(r"""(^|[\s{,])(["']?)""" + re.escape(key) + r"""\2\s*(=|\.)""")
    for lineno, line in enumerate(text.splitlines(), start=1):
        if pattern.search(line):
            return lineno
    return None


def validate_cases(loaded: LoadedSweep, cases: Sequence[Case]) -> tuple[LoadedScenario, ...]:
    """The validated scenario of every case, in order.  A case the stability certificate
    says diverges is valid here: a sweep runs it and records what happens.

    Raises:
        SweepError: every problem of every case at once.
    """
    problems = CaseProblems(loaded)
    scenarios = [s for _, s in iter_validated(loaded, cases, problems)]
    problems.raise_if_any()
    return tuple(s for s in scenarios if s is not None)


def request_key(request: FmuRequest, fmi: int = 2) -> str:
    """A hex digest of the request's build input: model class, name, description and
    variables (with start values), extra metadata, integration step, plant kind and the
    FMI version (FMI 2's keys are those of before ``simulation.fmi`` existed)."""
    m = request.model
    key = (type(m).__name__, m.name, m.description, m.states, m.inputs, m.outputs,
           m.parameters, sorted(m.extra.items()), float(request.integration_step),
           request.plant.value if request.plant else None)
    text = repr(key if fmi == 2 else (*key, f"fmi{fmi}"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True, slots=True)
class CaseFmus:
    """One case's FMUs: the controller (None: third-party), ``(kind, FMU)`` per plant and
    the on-board estimator (None: none)."""

    controller: FmuRef | None
    plants: tuple[tuple[str, FmuRef], ...]
    estimator: FmuRef | None = None

    @property
    def shas(self) -> tuple[str, ...]:
        refs = (([self.controller] if self.controller else []) + [r for _, r in self.plants]
                + ([self.estimator] if self.estimator else []))
        return tuple(r.sha256 for r in refs)


@dataclass(frozen=True, slots=True)
class FmuStore:
    """The sweep's built FMUs: per case its refs, and per sha256 the file on the client."""

    cases: tuple[CaseFmus, ...]
    files: dict[str, Path]

    def record(self, root: Path) -> list[dict[str, str]]:
        """``sweep.json``'s FMU list: sha256 and path relative to ``root``, by sha256."""
        return [{"sha256": sha, "file": str(path.relative_to(root))}
                for sha, path in sorted(self.files.items())]
