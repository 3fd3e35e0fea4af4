"""niswarm.orchestrator.cli: the ``niswarm`` command line (``main``).

Only :func:`main` (the console entry point, :mod:`._entry`) is imported with the package;
``build_parser`` resolves lazily (PEP 562), so starting ``niswarm`` imports nothing heavy
before Ctrl-C is handled.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ._entry import main

__all__ = ["build_parser", "main"]

if TYPE_CHECKING:
    from ._main import build_parser


def __getattr__(name: str) -> Any:
    if name != "build_parser":
        raise AttributeError(f"module 'niswarm.orchestrator.cli' has no attribute {name!r}")
    value = importlib.import_module("._main", __name__).build_parser
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
