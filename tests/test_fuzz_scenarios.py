"""Fuzzing ``niswarm validate`` and ``niswarm check`` with mutated shipped scenarios.

Each example parses ``scenarios/*.toml``, applies a few mutations (delete a field, change
its type, extreme numbers, deep nesting, huge or unicode strings, unknown keys, or a
damaged text), writes the result and runs the command line in-process.  It must never
raise, never hang (a SIGALRM bound per example), and ``validate``'s exit code must equal
the number of problems it prints (capped at 255), with a located JSON record for each.

CI runs a bounded number of examples; ``NISWARM_FUZZ_EXAMPLES=5000`` runs more.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import os
import signal
import tempfile
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from niswarm.orchestrator.cli import main

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
BASES = {p.name: tomllib.loads(p.read_text()) for p in SHIPPED}
EXAMPLES = int(os.environ.get("NISWARM_FUZZ_EXAMPLES", "60"))
SECONDS_PER_EXAMPLE = 60  # a hang, not a slow example, on a loaded 2-core machine


class _Deep:
    """A value written as ``depth`` nested arrays (the serializer must not recurse on it)."""

    def __init__(self, depth: int) -> None:
        self.depth = depth


# ------------------------------------------------------------------ TOML writer (inline)
def _key(name: str) -> str:
    return json.dumps(name, ensure_ascii=False)


def _value(v: Any) -> str:
    if isinstance(v, _Deep):
        return "[" * v.depth + "]" * v.depth
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def to_toml(data: dict[str, Any]) -> str:
    """Every top-level key as ``key = inline value`` (valid TOML for any table)."""
    return "\n".join(f"{_key(k)} = {_value(v)}" for k, v in data.items()) + "\n"


# ------------------------------------------------------------------ mutations
def _paths(data: Any, prefix: tuple = ()) -> Iterator[tuple]:
    if isinstance(data, dict):
        for k, v in data.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(data, list):
        for k, v in enumerate(data):
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))


def _parent(data: Any, path: tuple) -> Any:
    for part in path[:-1]:
        data = data[part]
    return data


EXTREME = st.sampled_from([0, -1, 1e308, -1e308, 5e-324, -5e-324, 1e-300, 1e300, 0.0, -0.0,
                           float("inf"), float("-inf"), float("nan"), 2**63 - 1, -(2**63),
                           10**30, 0.125, 1e9, 1e10])
VALUES = st.one_of(
    EXTREME,
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
    st.booleans(),
    st.text(max_size=30),
    st.sampled_from(["", "x" * 100_000, "é∂ƒ😀\u202e\x00", "../../etc/passwd", "cf1", "T1",
                     "A", "circle", "static", "zero", "bumpless", "quadcopter"]),
    st.lists(st.floats(allow_nan=False, width=32), max_size=5),
    st.builds(dict),
    st.builds(list),
    st.builds(_Deep, st.sampled_from([2, 10, 33, 100, 600])),
)


@st.composite
def mutated(draw: st.DrawFn) -> str:
    name = draw(st.sampled_from(sorted(BASES)))
    data = copy.deepcopy(BASES[name])
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(data))
        action = draw(st.sampled_from(["delete", "replace", "replace", "add", "duplicate"]))
        if action == "add" or not paths:
            target = data if not paths else _parent(data, draw(st.sampled_from(paths)) + ("",))
            if isinstance(target, dict):
                target[draw(st.text(min_size=1, max_size=12))] = draw(VALUES)
            elif isinstance(target, list):
                target.append(draw(VALUES))
            continue
        path = draw(st.sampled_from(paths))
        parent = _parent(data, path)
        if action == "delete":
            del parent[path[-1]]
        elif action == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(parent[path[-1]]))
        else:
            parent[path[-1]] = draw(VALUES)
    text = to_toml(data)
    damage = draw(st.sampled_from(["none", "none", "none", "truncate", "insert"]))
    if damage == "truncate":
        text = text[: draw(st.integers(0, len(text)))]
    elif damage == "insert":
        at = draw(st.integers(0, len(text)))
        text = text[:at] + draw(st.sampled_from(["[", "{", "\"", "'''", "\x00", "é", "=", "\n[[a]]\n"])) + text[at:]
    return text


# ------------------------------------------------------------------ the property
class Hang(BaseException):
    """Raised by SIGALRM; a BaseException so no ``except Exception`` can swallow it."""


@contextlib.contextmanager
def _bounded(seconds: int) -> Iterator[None]:
    def hang(*_: Any) -> None:
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def check_one(text: str) -> None:
    """The property: no exception, no hang, exit code = problems printed, all located."""
    with tempfile.TemporaryDirectory() as tmp, _bounded(SECONDS_PER_EXAMPLE):
        path = Path(tmp) / "fuzz.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        code, out, err = _cli(["validate", "--json", str(path)])
        assert "internal error" not in err and "Traceback" not in err, err
        problems = json.loads(out)
        assert code == min(len(problems), 255), (code, problems)
        for p in problems:
            assert p["file"] == str(path) and p["path"] and p["message"], p
        text_code, text_out, _ = _cli(["validate", str(path)])
        assert text_code == code
        assert len([line for line in text_out.splitlines() if not line.endswith(": valid")]) == len(problems)
        if code == 0:  # a valid mutant: its certificate too must come out clean
            check_code, _, check_err = _cli(["check", str(path)])
            assert check_code in (0, 1) and "internal error" not in check_err, check_err


@settings(max_examples=EXAMPLES, deadline=None, derandomize=EXAMPLES <= 200,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(text=mutated())
def test_mutated_scenarios_never_traceback(text: str) -> None:
    check_one(text)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.name for p in SHIPPED])
def test_writer_round_trips_the_shipped_scenarios(path: Path) -> None:
    """The fuzzer's TOML writer is faithful: an unmutated scenario reads back equal."""
    assert tomllib.loads(to_toml(BASES[path.name])) == BASES[path.name]
    check_one(to_toml(BASES[path.name]))
