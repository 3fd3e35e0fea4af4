"""Nesting limits: a scenario nested deeper than any real one is refused with its line.

``tomllib`` parses arrays and inline tables recursively, so ~500 nested brackets exhaust
Python's stack; a deep chain of dotted keys parses fine but yields a value whose ``repr``
does the same.  :func:`text_nesting_problem` scans the TOML text (strings and comments
skipped) before it is parsed; :func:`data_nesting_problem` walks a parsed table without
recursion.  Both report the first place deeper than :data:`MAX_NESTING`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

__all__ = ["MAX_NESTING", "text_nesting_problem", "data_nesting_problem"]

MAX_NESTING = 32
"""Deepest nesting of tables and arrays accepted (the format itself needs at most 6)."""

_OPEN, _CLOSE = "[{", "]}"


def _too_deep(depth: int) -> str:
    return f"nested {depth} levels deep: a scenario nests at most {MAX_NESTING} arrays or tables"


def _string_end(text: str, i: int) -> int:
    """Index just past the TOML string starting at ``text[i]`` (a quote)."""
    quote = text[i]
    triple = text.startswith(quote * 3, i)
    delim = quote * 3 if triple else quote
    j = i + len(delim)
    while j < len(text):
        ch = text[j]
        if ch == "\\" and quote == '"':
            j += 2
            continue
        if text.startswith(delim, j):
            return j + len(delim)
        if ch == "\n" and not triple:
            return j  # unterminated: the parser will say so
        j += 1
    return j


def _brackets(text: str) -> Iterator[tuple[str, int]]:
    """Every bracket outside strings and comments, with its 1-based line."""
    line, i = 1, 0
    while i < len(text):
        ch = text[i]
        if ch in "\"'":
            end = _string_end(text, i)
            line += text.count("\n", i, end)
            i = end
            continue
        if ch == "#":
            end = text.find("\n", i)
            i = len(text) if end < 0 else end
            continue
        if ch == "\n":
            line += 1
        elif ch in _OPEN or ch in _CLOSE:
            yield ch, line
        i += 1


def text_nesting_problem(text: str) -> tuple[int, str] | None:
    """``(line, message)`` of the first bracket nested deeper than :data:`MAX_NESTING`."""
    depth = 0
    for ch, line in _brackets(text):
        depth = depth + 1 if ch in _OPEN else max(depth - 1, 0)
        if depth > MAX_NESTING:
            return line, _too_deep(depth)
    return None


def data_nesting_problem(data: Any) -> tuple[tuple[str | int, ...], str] | None:
    """``(location, message)`` of the first value nested deeper than :data:`MAX_NESTING`."""
    stack: list[tuple[Any, tuple[str | int, ...]]] = [(data, ())]
    while stack:
        value, loc = stack.pop()
        if len(loc) > MAX_NESTING:
            return loc[:MAX_NESTING], _too_deep(len(loc))
        if isinstance(value, dict):
            stack.extend((v, (*loc, str(k))) for k, v in value.items())
        elif isinstance(value, (list, tuple)):
            stack.extend((v, (*loc, k)) for k, v in enumerate(value))
    return None
