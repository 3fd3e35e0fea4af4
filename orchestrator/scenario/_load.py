"""Reading a scenario file: TOML syntax, schema, then cross-field checks.

Every stage collects all of its problems with their locations; :func:`load_scenario`
raises one :class:`ScenarioError` listing them, :func:`validate_file` returns them.
Bad input never produces a traceback.
"""

from __future__ import annotations

import copy
import os
import re
import select
import stat
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, get_args

from pydantic import TypeAdapter, ValidationError

from niswarm.models import TheoryMemo

from ._checks import semantic_problems
from ._format import Formation, PlantKind, Scenario, Trajectory
from ._nesting import data_nesting_problem, text_nesting_problem
from ._problems import Problem, ProblemKind, ScenarioError, format_path
from ._theory import stability_problems
from ._toml_lines import TomlLineIndex
from ._transforms import with_plant

__all__ = ["Inspection", "LoadedScenario", "inspect_file", "inspect_text", "load_scenario",
           "loads_scenario", "schema_problems", "switched_plant_problems", "toml_syntax_problem",
           "validate_file", "validate_scenario", "parse_scenario_text"]

_TOML_LINE = re.compile(r"\(at line (\d+), column (\d+)\)")
_UNION_PARENTS = {"trajectory", "formation"}


@dataclass(frozen=True, slots=True)
class LoadedScenario:
    """A validated scenario and where it came from.

    Attributes:
        scenario: the frozen, validated record.
        source: the file it was read from (for text or a dict: ``base_dir / "<string>"``);
            relative FMU paths in the scenario resolve against ``source.parent``.
        text: the TOML text as read ("" when built from a dict).
        certified: the plant switches (``run --plant``; None: the scenario as written) its
            validation certified stable (``load_scenario`` / ``loads_scenario`` without
            ``allow_unstable``), so ``run_scenario`` need not certify them again; empty:
            none (built by hand, or loaded with ``allow_unstable``).
    """

    scenario: Scenario
    source: Path
    text: str
    certified: tuple[PlantKind | None, ...] = ()

    @property
    def base_dir(self) -> Path:
        """The folder relative FMU paths resolve against."""
        return self.source.parent


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _num(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _message(error: dict[str, Any], field: str) -> str:
    kind = error["type"]
    ctx = {k: _num(v) for k, v in (error.get("ctx") or {}).items()}
    got = _describe(error.get("input"))
    if kind == "missing" and isinstance(error["loc"][-1], int):
        return f"'{field}' is missing (got {got}; expected more items)"
    simple = {
        "greater_than": lambda: f"'{field}' must be > {ctx.get('gt')} (got {got})",
        "greater_than_equal": lambda: f"'{field}' must be >= {ctx.get('ge')} (got {got})",
        "less_than": lambda: f"'{field}' must be < {ctx.get('lt')} (got {got})",
        "missing": lambda: f"required field '{field}' is missing",
        "extra_forbidden": lambda: f"unknown field '{field}'",
        "too_short": lambda: f"'{field}' needs at least {ctx.get('min_length')} item(s) (got {got})",
        "too_long": lambda: f"'{field}' takes at most {ctx.get('max_length')} item(s) (got {got})",
        "string_too_long": lambda: (
            f"'{field}' takes at most {ctx.get('max_length')} characters (got {got})"),
        "string_too_short": lambda: (
            f"'{field}' needs at least {ctx.get('min_length')} character(s) (got {got})"),
        "string_pattern_mismatch": lambda: (
            f"'{field}' must be an identifier of letters, digits, '_' or '-' (got {got})"),
        "union_tag_invalid": lambda: (
            f"unknown kind {ctx.get('tag')!r}; expected one of {ctx.get('expected_tags')}"),
        "union_tag_not_found": lambda: "'kind' is missing (one of the kinds is required)",
        "enum": lambda: f"'{field}' must be one of {ctx.get('expected')} (got {got})",
        "finite_number": lambda: f"'{field}' must be a finite number (got {got})",
    }
    if kind in simple:
        return simple[kind]()
    if kind in {"float_type", "float_parsing", "int_type", "int_parsing", "int_from_float",
                "bool_type", "bool_parsing", "string_type", "tuple_type", "list_type",
                "dict_type", "model_type"}:
        expected = kind.split("_")[0].replace("model", "table").replace("dict", "table")
        return f"'{field}' must be of type {expected} (got {got})"
    if kind == "value_error":
        return f"'{field}' {error['msg'].removeprefix('Value error, ')} (got {got})"
    return f"'{field}': {error['msg']} (got {got})"


def _kind_tags() -> frozenset[str]:
    tags: set[str] = set()
    for union in (Trajectory, Formation):
        for member in get_args(get_args(union)[0]):
            tags.update(get_args(member.model_fields["kind"].annotation))
    return frozenset(tags)


_TAGS = _kind_tags()


def _clean_loc(loc: tuple[Any, ...]) -> tuple[str | int, ...]:
    """Drop the discriminator tag pydantic inserts into a union member's location."""
    return tuple(part for k, part in enumerate(loc)
                 if not (k > 0 and loc[k - 1] in _UNION_PARENTS and part in _TAGS))


def _counted_failed_items(item: dict[str, Any]) -> bool:
    """pydantic also reports ``too_short`` for a list whose items all failed: the list
    was long enough, its items' own errors say what is wrong."""
    given = item.get("input")
    least = (item.get("ctx") or {}).get("min_length")
    return (item["type"] == "too_short" and isinstance(given, (list, tuple))
            and isinstance(least, int) and len(given) >= least)


def toml_syntax_problem(error: tomllib.TOMLDecodeError, file: str) -> Problem:
    """The problem a TOML syntax error in ``file`` is, with the line the parser names."""
    match = _TOML_LINE.search(str(error))
    return Problem(file, "<toml>", f"TOML syntax error: {error}", int(match.group(1)) if match else None)


def schema_problems(error: ValidationError, file: str, lines: TomlLineIndex) -> list[Problem]:
    """Every item of a pydantic ``error`` as a :class:`Problem` in ``file`` (field path, line
    from ``lines``), one per failed field."""
    problems = []
    for item in error.errors(include_url=False):
        if _counted_failed_items(item):
            continue
        loc = _clean_loc(tuple(item["loc"]))
        names = [p for p in loc if isinstance(p, str)]
        field = names[-1] if names else "value"
        if loc and isinstance(loc[-1], int):
            field = f"{field}[{loc[-1]}]"
        path = format_path(loc)
        problems.append(Problem(file, path, _message(item, field), lines.line_of(path)))
    return problems


@dataclass(frozen=True, slots=True)
class Inspection:
    """Every problem of a scenario and what can still be computed from it.

    Attributes:
        scenario: the validated record when there is no problem; else the record built
            from the sections without schema errors (defaults elsewhere) when
            ``certifiable``; else None.
        problems: every problem of every stage that could run.
        certifiable: the stability certificate can be computed from ``scenario`` (a valid
            controller and a name-consistent graph; ``niswarm check`` prints it).
    """

    scenario: Scenario | None
    problems: tuple[Problem, ...]
    certifiable: bool

    @property
    def valid(self) -> bool:
        return not self.problems


def parse_scenario_text(text: str, *, file: str, base_dir: Path, allow_unstable: bool = False,
                        memo: TheoryMemo | None = None) -> tuple[Scenario | None, list[Problem]]:
    """Parse TOML text into a Scenario; return it (or None) and every problem found.

    ``allow_unstable``: do not count an unstable certificate as a problem; ``memo``: as
    :func:`loads_scenario`'s.
    """
    found = inspect_text(text, file=file, base_dir=base_dir, allow_unstable=allow_unstable, memo=memo)
    return (found.scenario if found.valid else None), list(found.problems)


def inspect_text(text: str, *, file: str, base_dir: Path, allow_unstable: bool = False,
                 memo: TheoryMemo | None = None) -> Inspection:
    """Every problem of TOML text (as :func:`parse_scenario_text`) and what still computes."""
    deep = text_nesting_problem(text)
    if deep is not None:
        return Inspection(None, (Problem(file, "<toml>", deep[1], deep[0]),), False)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        return Inspection(None, (_syntax_problem(exc, file, text),), False)
    except RecursionError:  # the pre-scan should have caught it; never a traceback
        return Inspection(None, (Problem(file, "<toml>", "nested too deeply for the TOML parser"),), False)
    return _inspect_data(data, file=file, base_dir=base_dir, lines=TomlLineIndex(text),
                         allow_unstable=allow_unstable, memo=memo)


_OPENING_SCAN = 200  # prefixes parsed at most to find where an unclosed value opened


def _syntax_problem(exc: tomllib.TOMLDecodeError, file: str, text: str) -> Problem:
    """The syntax error at its line; one "at end of document" (an unclosed array, table or
    string) at the line where the unclosed value opened."""
    match = _TOML_LINE.search(str(exc))
    if match:
        return Problem(file, "<toml>", f"TOML syntax error: {exc}", int(match.group(1)))
    lines = text.splitlines()
    opened = _opening_line(lines)
    if opened is None:
        return Problem(file, "<toml>", f"TOML syntax error: {exc} (the file has {len(lines)} lines)",
                       max(len(lines), 1))
    return Problem(file, "<toml>", f"TOML syntax error: {exc}: the value opened at line {opened} "
                   "is never closed", opened)


def _opening_line(lines: list[str]) -> int | None:
    """The first line of the value left open at the end: the line after the longest
    prefix of whole lines that parses (the value runs from there to the end)."""
    for count in range(len(lines) - 1, max(len(lines) - 1 - _OPENING_SCAN, -1), -1):
        try:
            tomllib.loads("\n".join(lines[:count]))
        except tomllib.TOMLDecodeError:
            continue
        except RecursionError:
            return None
        return count + 1
    return None


def _inspect_data(data: Any, *, file: str, base_dir: Path, lines: TomlLineIndex,
                  allow_unstable: bool = False, memo: TheoryMemo | None = None) -> Inspection:
    deep = data_nesting_problem(data)
    if deep is not None:
        path = format_path(deep[0])
        return Inspection(None, (Problem(file, path, deep[1], lines.line_of(path)),), False)
    try:
        scenario = Scenario.model_validate(data)
        schema: list[Problem] = []
        valid: frozenset[str] | None = None
    except ValidationError as exc:
        schema = schema_problems(exc, file, lines)
        scenario, valid = _valid_sections(data, exc)
    memo = TheoryMemo(size=16) if memo is None else memo  # one validation: SNI and graph once
    findings = semantic_problems(scenario, base_dir=base_dir, valid=valid, memo=memo)
    problems = schema + [Problem(file, path, message, lines.line_of(path))
                         for path, message in findings.problems]
    if findings.controller_ok and not allow_unstable:
        problems += [Problem(file, path, message, lines.line_of(path), ProblemKind.UNSTABLE)
                     for path, message in stability_problems(
                         scenario, pinned_modes_only=not findings.theory_ok, memo=memo)]
    keep = not problems or findings.certifiable
    return Inspection(scenario if keep else None, tuple(problems), findings.certifiable)


def _parse_data(data: Any, *, file: str, base_dir: Path, lines: TomlLineIndex,
                allow_unstable: bool = False,
                memo: TheoryMemo | None = None) -> tuple[Scenario | None, list[Problem]]:
    found = _inspect_data(data, file=file, base_dir=base_dir, lines=lines, allow_unstable=allow_unstable,
                          memo=memo)
    return (found.scenario if found.valid else None), list(found.problems)


def _valid_sections(data: Any, error: ValidationError) -> tuple[Scenario, frozenset[str]]:
    """The top-level sections without schema errors, validated on their own, so the
    cross-field checks that need only those can still run (every problem at once).
    An unknown key is reported and otherwise ignored: its section still counts."""
    errors = error.errors()
    if not isinstance(data, dict):
        return Scenario.model_construct(), frozenset()
    data = _without_unknown_keys(data, [tuple(e["loc"]) for e in errors if e["type"] == "extra_forbidden"])
    failed = {item["loc"][0] for item in errors if item["loc"] and item["type"] != "extra_forbidden"}
    if not failed and any(not e["loc"] for e in errors):
        return Scenario.model_construct(), frozenset()
    values: dict[str, Any] = {}
    for name, info in Scenario.model_fields.items():
        if name in failed:
            continue
        try:
            if name in data:
                values[name] = TypeAdapter(info.rebuild_annotation()).validate_python(data[name])
            elif not info.is_required():
                values[name] = info.get_default(call_default_factory=True)
        except ValidationError:  # an unknown key stripped from a union member's table
            continue
    given = {name for name in values if name in data}  # what the file sets, as model_validate
    return Scenario.model_construct(given, **values), frozenset(values)


def _without_unknown_keys(data: dict[str, Any], locs: list[tuple[Any, ...]]) -> dict[str, Any]:
    """A copy of ``data`` without the keys at ``locs`` (pydantic's ``extra_forbidden``
    locations; a discriminated union's tag in the location is skipped)."""
    if not locs:
        return data
    out = copy.deepcopy(data)
    for loc in locs:
        node: Any = out
        for part in loc[:-1]:
            if isinstance(node, dict) and part in node:
                node = node[part]
            elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
                node = node[part]
            # else: a union tag pydantic added to the location: stay on this table
        if isinstance(node, dict):
            node.pop(loc[-1], None)
    return out


MAX_SCENARIO_BYTES = 4 * 1024 * 1024
"""Largest scenario file read [bytes] (4 MiB; the shipped ones are under 5 KiB)."""


def _read_bounded(handle: BinaryIO, limit: int) -> bytes:
    """Up to ``limit`` bytes of ``handle`` (unbuffered).  From a pipe (a FIFO, ``<(…)``) it
    waits in short ``select`` slices, so Ctrl-C or SIGTERM arriving while it waits for the
    writer is handled within 0.25 s: a signal that lands just before a blocking read()
    would otherwise wait for that read to return (CPython runs handlers between bytecodes)."""
    pipe = not stat.S_ISREG(os.fstat(handle.fileno()).st_mode)
    chunks: list[bytes] = []
    size = 0
    while size < limit:
        while pipe and not select.select([handle], [], [], 0.25)[0]:
            pass  # each slice returns to the interpreter: pending signal handlers run here
        chunk = handle.read(min(1 << 16, limit - size))
        if not chunk:
            break
        chunks.append(chunk)
        size += len(chunk)
    return b"".join(chunks)


def _read(path: Path) -> tuple[str | None, list[Problem]]:
    """The file's text, read at most :data:`MAX_SCENARIO_BYTES` + 1 bytes (``/dev/zero``
    or a huge file is refused without being read whole)."""
    try:
        with path.open("rb", buffering=0) as handle:
            data = _read_bounded(handle, MAX_SCENARIO_BYTES + 1)
        if len(data) > MAX_SCENARIO_BYTES:
            return None, [Problem(str(path), "<file>", f"larger than the {MAX_SCENARIO_BYTES} byte "
                                  "limit for a scenario file")]
        return data.decode("utf-8"), []
    except FileNotFoundError:
        return None, [Problem(str(path), "<file>", "no such file")]
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # ValueError: NUL in the path
        return None, [Problem(str(path), "<file>", f"cannot read: {exc}")]


def inspect_file(path: str | Path, *, allow_unstable: bool = False) -> Inspection:
    """Every problem of the scenario file at ``path`` and what can still be computed
    (``niswarm check`` prints the certificate of a file with problems when it can)."""
    path = Path(path)
    text, problems = _read(path)
    if text is None:
        return Inspection(None, tuple(problems), False)
    return inspect_text(text, file=str(path), base_dir=path.parent, allow_unstable=allow_unstable)


def validate_file(path: str | Path, *, allow_unstable: bool = False) -> list[Problem]:
    """Every problem in the scenario file at ``path`` (empty when it is valid).

    Args:
        path: a TOML scenario file.
        allow_unstable: do not report an unstable certificate (a :class:`ProblemKind`
            ``unstable`` problem: the sampled-data loop diverges at this step).
    """
    path = Path(path)
    text, problems = _read(path)
    if text is None:
        return problems
    _, problems = parse_scenario_text(text, file=str(path), base_dir=path.parent,
                                      allow_unstable=allow_unstable)
    return problems


def validate_scenario(source: str | Mapping[str, Any], *, base_dir: Path | None = None,
                      file: str = "<string>", allow_unstable: bool = False) -> list[Problem]:
    """Every problem of a scenario given as TOML text or as a dict (empty when valid).

    Args:
        source: TOML text, or the parsed table (a mapping) of a scenario.
        base_dir: folder relative FMU paths resolve against (default: the current folder).
        file: the name problems carry in their location.
        allow_unstable: do not report an unstable certificate.
    """
    return _parse_source(source, base_dir=base_dir, file=file, allow_unstable=allow_unstable)[1]


def _parse_source(source: str | Mapping[str, Any], *, base_dir: Path | None, file: str,
                  allow_unstable: bool, memo: TheoryMemo | None = None) -> tuple[Scenario | None, list[Problem]]:
    base = Path.cwd() if base_dir is None else Path(base_dir)
    if isinstance(source, str):
        return parse_scenario_text(source, file=file, base_dir=base, allow_unstable=allow_unstable,
                                   memo=memo)
    if not isinstance(source, Mapping):
        raise TypeError(f"'source' must be TOML text or a mapping (got {type(source).__name__})")
    return _parse_data(dict(source), file=file, base_dir=base, lines=TomlLineIndex(""),
                       allow_unstable=allow_unstable, memo=memo)


def loads_scenario(source: str | Mapping[str, Any], *, base_dir: Path | None = None,
                   file: str = "<string>", allow_unstable: bool = False,
                   memo: TheoryMemo | None = None) -> LoadedScenario:
    """Validate a scenario given as TOML text or as a dict.

    Args:
        source: TOML text, or the parsed table (a mapping) of a scenario.
        base_dir: folder relative FMU paths resolve against (default: the current folder).
        file: the name problems carry in their location.
        allow_unstable: accept a scenario whose certificate says the run diverges.
        memo: a :class:`~niswarm.models.TheoryMemo` shared by the scenarios of one plan
            (a sweep's cases): the theory an earlier scenario computed for the same
            inputs (SNI test, Assumptions, certificate) is taken from it; the verdict is
            the same as without.

    Returns:
        The :class:`LoadedScenario` (``source`` = ``base_dir / file``).

    Raises:
        ScenarioError: listing every problem (a ValueError).
    """
    scenario, problems = _parse_source(source, base_dir=base_dir, file=file,
                                       allow_unstable=allow_unstable, memo=memo)
    if scenario is None:
        raise ScenarioError(problems)
    base = Path.cwd() if base_dir is None else Path(base_dir)
    return LoadedScenario(scenario=scenario, source=base / file,
                          text=source if isinstance(source, str) else "",
                          certified=() if allow_unstable else (None,))


def load_scenario(path: str | Path, *, allow_unstable: bool = False,
                  plant: PlantKind | None = None) -> LoadedScenario:
    """Load and validate a scenario file.

    Args:
        path: a TOML scenario file (``docs/scenario.md``).
        allow_unstable: accept a scenario whose certificate says the run diverges.
        plant: validate the scenario as it flies with every built-in plant switched to
            this kind (``run --plant``; e.g. an IMU estimator needs quadcopters); the
            returned record is the file's, unswitched.

    Raises:
        ScenarioError: listing every problem with file, field path and line (a ValueError).
    """
    path = Path(path)
    text, problems = _read(path)
    if text is None:
        raise ScenarioError(problems)
    # with a plant switch the certificate that counts is the switched scenario's
    scenario, problems = parse_scenario_text(text, file=str(path), base_dir=path.parent,
                                             allow_unstable=allow_unstable or plant is not None)
    if scenario is not None and plant is not None:
        problems = switched_plant_problems(scenario, plant, file=str(path), base_dir=path.parent,
                                           lines=TomlLineIndex(text), allow_unstable=allow_unstable)
    if scenario is None or problems:
        raise ScenarioError(problems)
    return LoadedScenario(scenario=scenario, source=path, text=text,
                          certified=() if allow_unstable else (plant,))


def switched_plant_problems(scenario: Scenario, plant: PlantKind, *, file: str, base_dir: Path,
                            lines: TomlLineIndex | None = None,
                            allow_unstable: bool = False) -> list[Problem]:
    """Every problem of a valid ``scenario`` flown with its built-in plants switched to
    ``plant`` (:func:`with_plant`), each message saying so."""
    lines = lines if lines is not None else TomlLineIndex("")
    switched = with_plant(scenario, plant)
    findings = semantic_problems(switched, base_dir=base_dir)
    found = [(path, message, ProblemKind.INVALID) for path, message in findings.problems]
    if findings.theory_ok and not allow_unstable:
        found += [(path, message, ProblemKind.UNSTABLE) for path, message in stability_problems(switched)]
    where = f"with every plant a {PlantKind(plant).value} (--plant): "
    return [Problem(file, path, where + message, lines.line_of(path), kind) for path, message, kind in found]
