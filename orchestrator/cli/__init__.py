"""niswarm.orchestrator.cli: the ``niswarm`` command line (``main``)."""

from ._main import build_parser, main

__all__ = ["build_parser", "main"]
