"""The per-user build cache: compiled artefacts stored under a content-addressed key.

A second run of the same scenario compiles nothing: :func:`~niswarm.fmus.build_fmu` looks
its FMU up here by a key that hashes everything the bytes depend on (the model
description, which holds the GUID of every generated source and of the C wrapper; the
compiler command, its resolved path, size and mtime; the compile flags; the FMI headers;
the platform), and the master's batch loop library does the same.

Location: ``$NISWARM_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/niswarm`` (default
``~/.cache/niswarm``); ``NISWARM_NO_CACHE=1`` (or ``true``/``yes``) disables it.  Entries
are written to a private temporary name in their folder and renamed into place, so
concurrent writers (two runs building the same FMU at once) end with one complete entry
and a reader never sees a half-written one.  Entries are never modified in place; delete
the folder to reclaim space.
"""

from __future__ import annotations

import hashlib
import os
import shlex
import shutil
import tempfile
from collections.abc import Iterable
from pathlib import Path

__all__ = ["CACHE_ENV", "NO_CACHE_ENV", "cache_dir", "cache_key", "compiler_command",
           "compiler_identity", "store_bytes"]

CACHE_ENV = "NISWARM_CACHE_DIR"
NO_CACHE_ENV = "NISWARM_NO_CACHE"
_TRUE = {"1", "true", "yes", "on"}


def cache_dir(kind: str) -> Path | None:
    """The cache folder for ``kind`` (``"fmus"``, ``"batch"``), or None when disabled.

    Args:
        kind: a sub-folder name.

    Returns:
        ``<root>/<kind>`` (not created here), or None when ``NISWARM_NO_CACHE`` is set.
    """
    if os.environ.get(NO_CACHE_ENV, "").strip().lower() in _TRUE:
        return None
    root = os.environ.get(CACHE_ENV, "").strip()
    if root:
        return Path(root).expanduser() / kind
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "niswarm" / kind


def compiler_command() -> list[str]:
    """The C compiler command: ``$CC`` split like a shell would (default ``gcc``)."""
    return shlex.split(os.environ.get("CC", "gcc")) or ["gcc"]


def compiler_identity(cc: list[str]) -> bytes:
    """What identifies the compiler for the cache key: the command, and the resolved
    executable's path, size and modification time (an upgraded compiler gives a new key).

    Raises:
        FileNotFoundError: when the executable is not on PATH.
    """
    exe = shutil.which(cc[0])
    if exe is None:
        raise FileNotFoundError(f"C compiler {cc[0]!r} not found (set CC or install gcc)")
    st = Path(exe).resolve().stat()
    return "\x00".join([*cc, str(Path(exe).resolve()), str(st.st_size), str(st.st_mtime_ns)]).encode()


def cache_key(parts: Iterable[bytes]) -> str:
    """sha256 (hex) of ``parts``, each length-prefixed so no two lists collide."""
    digest = hashlib.sha256()
    for part in parts:
        digest.update(len(part).to_bytes(8, "little"))
        digest.update(part)
    return digest.hexdigest()


def store_bytes(path: Path, data: bytes, *, mode: int = 0o644) -> None:
    """Write ``data`` to ``path`` atomically (private temporary name, then rename).

    Concurrent writers of the same content leave one complete file.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
