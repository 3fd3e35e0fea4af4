"""Problems found in a scenario file, each with its location, raised together once."""

from __future__ import annotations

import enum
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = ["Problem", "ProblemKind", "ScenarioError", "format_path"]


class ProblemKind(enum.StrEnum):
    """What a problem is about.

    ``invalid``: the file is wrong (syntax, schema, names, sizes, theory assumptions).
    ``unstable``: the file is well formed but the stability certificate says the run would
    diverge (the sampled-data loop at this communication step); ``--allow-unstable``
    (``allow_unstable=True``) accepts it.
    """

    INVALID = "invalid"
    UNSTABLE = "unstable"


def format_path(loc: Iterable[str | int]) -> str:
    """``("graph", "edges", 3, "between")`` -> ``graph.edges[3].between``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "<file>"


def _printable(text: str) -> str:
    """``text`` with every non-printable character (newline, CR, NUL, bidi controls ...)
    written as its Python escape, so one problem is always one terminal line."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
                   for ch in text)


@dataclass(frozen=True, slots=True)
class Problem:
    """One problem: ``file``, dotted ``path`` of the field, optional 1-based ``line``,
    and its ``kind`` (see :class:`ProblemKind`)."""

    file: str
    path: str
    message: str
    line: int | None = None
    kind: ProblemKind = ProblemKind.INVALID

    def __str__(self) -> str:
        """``file:line: path: message`` on one line (control characters escaped)."""
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return _printable(f"{where}: {self.path}: {self.message}")

    def to_dict(self) -> dict[str, object]:
        return {"file": self.file, "path": self.path, "line": self.line,
                "message": self.message, "kind": self.kind.value}


class ScenarioError(ValueError):
    """A scenario failed validation; ``problems`` lists every problem found."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems: tuple[Problem, ...] = tuple(problems)
        count = len(self.problems)
        head = f"{count} problem{'s' if count != 1 else ''} in scenario"
        super().__init__(head + ":\n" + "\n".join(f"  {p}" for p in self.problems))
