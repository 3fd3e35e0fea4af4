"""Best-effort map from a field path (``graph.edges[3]``) to its line in a TOML file.

``tomllib`` keeps no positions, so this scans the text: table headers, arrays of
tables, ``key = value`` lines and the elements of multi-line arrays written one per
line.  It never fails: unknown paths fall back to the nearest known prefix.
"""

from __future__ import annotations

import re

__all__ = ["TomlLineIndex"]

_KEY = r"[A-Za-z0-9_\-]+"
# the look-behind lets a match start only where a key starts: linear, not quadratic,
# on a long run of key characters (a 100 kB string value)
_INLINE_KEY = re.compile(rf"(?<![A-Za-z0-9_\-])({_KEY})\s*=")


def _strip_comment(line: str) -> str:
    quote: str | None = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            return line[:i]
    return line


def _bare(key: str) -> str:
    """A key as tomllib names it: ``"agents"`` and ``'agents'`` are ``agents``."""
    key = key.strip()
    return key[1:-1] if len(key) >= 2 and key[0] == key[-1] and key[0] in "\"'" else key


def _join(parts: list[str | int]) -> str:
    out = ""
    for part in parts:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else part)
    return out


class TomlLineIndex:
    """Index of the first line at which each field path appears."""

    def __init__(self, text: str) -> None:
        self._lines: dict[str, int] = {}
        self._scan(text.splitlines())

    def line_of(self, path: str) -> int | None:
        """Line of ``path`` or of its longest known prefix; None if nothing matches."""
        probe = path
        while probe:
            if probe in self._lines:
                return self._lines[probe]
            cut = max(probe.rfind("."), probe.rfind("["))
            if cut <= 0:
                break
            probe = probe[:cut]
        return self._lines.get(probe)

    # ------------------------------------------------------------------ scanning
    def _record(self, parts: list[str | int], lineno: int) -> None:
        self._lines.setdefault(_join(parts), lineno)

    def _resolve(self, names: list[str], counters: dict[tuple[str, ...], int]) -> list[str | int]:
        parts: list[str | int] = []
        for k, name in enumerate(names):
            parts.append(name)
            prefix = tuple(names[: k + 1])
            if prefix in counters:
                parts.append(counters[prefix])
        return parts

    def _scan(self, lines: list[str]) -> None:
        counters: dict[tuple[str, ...], int] = {}
        table: list[str | int] = []
        array: list[str | int] | None = None
        index = 0
        depth = 0
        for lineno, raw in enumerate(lines, start=1):
            line = _strip_comment(raw).strip()
            if not line:
                continue
            if array is not None:
                if line.startswith("{") or line.startswith("["):
                    self._record_element(array, index, line, lineno)
                    index += 1
                depth += line.count("[") - line.count("]")
                if depth <= 0:
                    array = None
                continue
            if line.startswith("[["):
                names = [_bare(n) for n in line.strip("[] ").split(".")]
                key = tuple(names)
                counters[key] = counters.get(key, -1) + 1
                table = self._resolve(names, counters)
                self._record_prefixes(table, lineno)
            elif line.startswith("["):
                names = [_bare(n) for n in line.strip("[] ").split(".")]
                table = self._resolve(names, counters)
                self._record_prefixes(table, lineno)
            elif "=" in line:
                key, _, value = line.partition("=")
                parts = table + [_bare(k) for k in key.split(".")]
                for end in range(len(table) + 1, len(parts)):  # a.b.c = 1 defines a, a.b
                    self._record(parts[:end], lineno)
                self._record(parts, lineno)
                value = value.strip()
                if value.startswith("["):
                    open_count = value.count("[") - value.count("]")
                    inner = value[1:]
                    if open_count > 0:
                        array, index, depth = parts, 0, open_count
                        if inner.strip().startswith("{"):
                            self._record_element(parts, 0, inner.strip(), lineno)
                            index = 1
                    else:
                        for k, chunk in enumerate(re.findall(r"\{[^}]*\}", inner)):
                            self._record_element(parts, k, chunk, lineno)

    def _record_prefixes(self, parts: list[str | int], lineno: int) -> None:
        """A header defines its path and every prefix: ``[a.b]`` defines ``a``, and
        ``[[failures]]`` both ``failures[0]`` and ``failures``."""
        for end in range(1, len(parts) + 1):
            self._record(parts[:end], lineno)

    def _record_element(self, array: list[str | int], index: int, text: str, lineno: int) -> None:
        element = array + [index]
        self._record(element, lineno)
        for key in _INLINE_KEY.findall(text):
            self._record(element + [key], lineno)
