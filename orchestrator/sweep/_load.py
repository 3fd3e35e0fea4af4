"""Reading a sweep file: TOML syntax, schema, cross-field checks, the base scenario.

Like the scenario loader, every problem is collected with its location and raised
once (:class:`SweepError`, a :class:`~niswarm.orchestrator.ScenarioError`).
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from ..scenario import Problem, ScenarioError, TomlLineIndex, schema_problems, toml_syntax_problem
from ._format import Combine, SweepSpec

__all__ = ["LoadedSweep", "SweepError", "load_sweep", "loads_sweep"]


class SweepError(ScenarioError):
    """A sweep (or one of its cases) failed validation; ``problems`` lists every problem."""


@dataclass(frozen=True, slots=True)
class LoadedSweep:
    """A validated sweep and its base scenario.

    Attributes:
        spec: the frozen sweep record.
        source: the sweep file (for text: ``base_dir / "<string>"``).
        text: the sweep's TOML text.
        base: the base scenario's table (a fresh dict per access is made by the caller).
        base_source: the base scenario's file (inline: the sweep file); relative FMU
            paths of every case resolve against its folder.
    """

    spec: SweepSpec
    source: Path
    text: str
    base: dict[str, Any]
    base_source: Path


def _toml(text: str, file: str) -> tuple[dict[str, Any] | None, list[Problem]]:
    try:
        return tomllib.loads(text), []
    except tomllib.TOMLDecodeError as exc:
        return None, [toml_syntax_problem(exc, file)]


def _cross_problems(spec: SweepSpec) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for k, axis in enumerate(spec.axes):
        draw = axis.random or axis.topology
        kind = "random" if axis.random is not None else "topology"
        if draw is not None and spec.combine is not Combine.RANDOM and draw.count is None:
            out.append((f"axes[{k}].{kind}.count",
                        f"a {kind} axis of a {spec.combine.value} sweep needs 'count'"))
        if draw is not None and spec.combine is Combine.RANDOM and draw.count is not None:
            out.append((f"axes[{k}].{kind}.count",
                        "'count' is not used on a random sweep (each sample draws once)"))
    if spec.combine is Combine.ZIP:
        lengths = {_axis_length(a) for a in spec.axes} - {None}
        if len(lengths) > 1:
            out.append(("axes", f"a zip sweep needs axes of one length (got {sorted(lengths)})"))
    return out


def _axis_length(axis: Any) -> int | None:
    if axis.values is not None:
        return len(axis.values)
    if axis.range is not None:
        return axis.range.num
    return (axis.random or axis.topology).count


def _base(spec: SweepSpec, sweep_file: Path, lines: TomlLineIndex,
          file: str) -> tuple[dict[str, Any] | None, Path, list[Problem]]:
    if isinstance(spec.scenario, dict):
        return dict(spec.scenario), sweep_file, []
    path = sweep_file.parent / spec.scenario
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = "no such file" if isinstance(exc, FileNotFoundError) else f"cannot read: {exc}"
        return None, path, [Problem(file, "scenario", f"base scenario {str(path)!r}: {reason}",
                                    lines.line_of("scenario"))]
    data, problems = _toml(text, str(path))
    return data, path, problems


def loads_sweep(text: str, *, file: Path | str) -> LoadedSweep:
    """Validate sweep TOML ``text`` read from ``file`` (its folder anchors the base path).

    Raises:
        SweepError: listing every problem with file, field path and line.
    """
    file = Path(file)
    data, problems = _toml(text, str(file))
    if data is None:
        raise SweepError(problems)
    lines = TomlLineIndex(text)
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise SweepError(schema_problems(exc, str(file), lines)) from None
    problems = [Problem(str(file), path, message, lines.line_of(path))
                for path, message in _cross_problems(spec)]
    base, base_source, base_problems = _base(spec, file, lines, str(file))
    problems += base_problems
    if problems or base is None:
        raise SweepError(problems)
    return LoadedSweep(spec, file, text, base, base_source)


def load_sweep(path: str | Path) -> LoadedSweep:
    """Load and validate a sweep file (``docs/sweep.md``).

    Raises:
        SweepError: listing every problem with file, field path and line (a ValueError).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SweepError([Problem(str(path), "<file>", "no such file")]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SweepError([Problem(str(path), "<file>", f"cannot read: {exc}")]) from None
    return loads_sweep(text, file=path)
