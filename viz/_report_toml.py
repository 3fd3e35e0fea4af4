"""A scenario record (``run.json["scenario"]``, JSON types) written back as TOML text.

Python's ``tomllib`` only reads; this writer covers what a scenario dump holds: tables,
arrays of tables, strings, booleans, integers, finite floats and (nested) arrays of
them. ``None`` fields are left out (TOML has no null; the scenario's default is None).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ["toml_dumps"]

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key, ensure_ascii=False)


def _value(value: Any) -> str:
    """One inline TOML value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"TOML scenario values must be finite (got {value!r})")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON escapes are TOML basic-string escapes
    if isinstance(value, Mapping):
        items = [f"{_key(k)} = {_value(v)}" for k, v in value.items() if v is not None]
        return "{ " + ", ".join(items) + " }" if items else "{}"
    if isinstance(value, Sequence):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _is_table_array(value: Any) -> bool:
    return (isinstance(value, Sequence) and not isinstance(value, str) and len(value) > 0
            and all(isinstance(v, Mapping) for v in value))


def _table(table: Mapping[str, Any], path: tuple[str, ...], out: list[str]) -> None:
    """Key/values of ``table`` first, then its sub-tables and arrays of tables in field order."""
    present = {k: v for k, v in table.items() if v is not None}
    subtables = {k: v for k, v in present.items() if isinstance(v, Mapping) and v}
    arrays = {k: v for k, v in present.items() if _is_table_array(v)}
    for k, v in present.items():
        if k not in subtables and k not in arrays:
            out.append(f"{_key(k)} = {_value(v)}")
    for k, v in present.items():  # headers in the record's own field order
        dotted = ".".join(_key(p) for p in (*path, k))
        for item in arrays.get(k, [v] if k in subtables else []):
            out.append("")
            out.append(f"[[{dotted}]]" if k in arrays else f"[{dotted}]")
            _table(item, (*path, k), out)


def toml_dumps(data: Mapping[str, Any]) -> str:
    """``data`` (JSON types: dict, list, str, bool, int, finite float, None) as TOML text.

    Raises:
        ValueError: for a non-finite float; TypeError: for any other type.
    """
    out: list[str] = []
    _table(data, (), out)
    return "\n".join(out).lstrip("\n") + "\n"
