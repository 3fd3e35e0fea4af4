"""Publishing a run directory: one consistent result set or none.

A run is written into a fresh staging folder beside its run directory
(``.<name>.staging-XXXX`` in the same parent, so on the same file system) and published
with one rename.  When a previous run directory is there, the two folders are exchanged
atomically (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames, between which the
directory is briefly absent) and the previous one is then deleted.  A reader therefore
sees the previous run, the new run, or (only on the fallback) no folder — never files of
two runs.  An interruption before the publish removes the staging folder and leaves the
previous run untouched.

A run directory belongs to niswarm: it is replaced as a whole (results, ``fmus/``, plots,
replays and any other file in it).  So that no other folder is ever replaced, an existing
``out`` must be an empty folder or a run directory (one with ``run.json``).

The same mechanism publishes other folders niswarm owns as a whole, each known by its own
marker file: ``StagedRun(out, marker="export.json")`` is how ``niswarm export`` publishes.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Self

__all__ = ["HELD_SIGNALS", "RunFolderError", "StagedRun", "check_run_folder", "signals_held"]

_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
HELD_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})  # what stops a run; what signals_held holds


class RunFolderError(OSError):
    """``out`` cannot be a run directory (a file, or a folder niswarm did not write)."""


def check_run_folder(out: Path, marker: str = "run.json") -> None:
    """Refuse an ``out`` that publishing would wrongly replace.

    Raises:
        RunFolderError: when ``out`` is a file, or a non-empty folder without ``marker``.
    """
    what = "a run directory" if marker == "run.json" else "a folder niswarm wrote"
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise RunFolderError(f"'out' {out} exists and is not a folder")
    if out.is_dir() and not (out / marker).is_file() and any(out.iterdir()):
        raise RunFolderError(
            f"'out' {out} is a folder that holds no {marker} (not {what}): niswarm "
            f"replaces {'a run directory' if marker == 'run.json' else 'such a folder'} as a "
            "whole, so it will not write into this one; choose "
            "a new or empty folder")


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories atomically; False when the platform cannot."""
    libc = ctypes.CDLL(None, use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is None:
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, f"cannot exchange {a} and {b}: {os.strerror(err)}")


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


@contextlib.contextmanager
def signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held (blocked for this thread) within the block and delivered when
    it ends, so that a publish, a set-up or a tear-down is never cut in the middle (the one
    home of this deferral: the master's interrupt handling uses it too)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, HELD_SIGNALS)
    except (AttributeError, OSError):  # pragma: no cover - no POSIX signal masks
        yield
        return
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class StagedRun:
    """A staging folder for one run, published into ``out`` in one step.

    Use as a context manager: leaving the block without :meth:`publish` (an error, Ctrl-C,
    SIGTERM) deletes the staging folder and leaves ``out`` as it was.

    Args:
        out: the run directory to publish into (see :func:`check_run_folder`).
        marker: the file that makes an existing ``out`` replaceable (``run.json``).

    Raises:
        RunFolderError: when ``out`` is not a place for a run directory.
    """

    def __init__(self, out: Path, marker: str = "run.json") -> None:
        self.out = Path(out).absolute()
        self.marker = marker
        check_run_folder(self.out, marker)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.staging-",
                                          dir=self.out.parent))
        os.chmod(self.path, 0o755)  # mkdtemp makes 0700; results are meant to be shared
        self.published = False

    def publish(self) -> None:
        """Make the staging folder ``out`` (replacing a previous run directory as a whole).

        Raises:
            RunFolderError: when ``out`` changed into a non-run folder meanwhile.
        """
        with signals_held():
            check_run_folder(self.out, self.marker)
            trash = self.path  # after an exchange, the previous run sits here
            if self.out.is_dir() and not _exchange(self.path, self.out):
                trash = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-",
                                              dir=self.out.parent))
                os.replace(self.out, trash / "run")
                os.replace(self.path, self.out)
            elif not self.out.is_dir():
                os.replace(self.path, self.out)
            self.published = True
            _fsync_dir(self.out.parent)
            shutil.rmtree(trash, ignore_errors=True)

    def discard(self) -> None:
        """Delete the staging folder (idempotent; after :meth:`publish`, the previous run)."""
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.discard()
