"""The installed version of niswarm, also set on the ``niswarm`` namespace package.

``niswarm`` is a namespace package (no ``__init__``); importing any of its sub-packages
sets ``niswarm.__version__`` from the installed distribution's metadata.
"""

from __future__ import annotations

import sys
from importlib import metadata

__all__ = ["__version__"]

try:
    __version__: str = metadata.version("niswarm")
except metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

_namespace = sys.modules.get("niswarm")
if _namespace is not None:
    _namespace.__version__ = __version__  # type: ignore[attr-defined]
