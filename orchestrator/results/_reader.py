"""A run directory read back: :class:`Results` (arrays by name, metrics, run.json)."""

from __future__ import annotations

import json
import zipfile
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._recording import Recording, RecordingError, load_recording

__all__ = ["Results", "RESULT_FILES"]

RESULT_FILES = ("results.npz", "results.csv", "metrics.json", "run.json")


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise RecordingError(f"{path}: not readable JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise RecordingError(f"{path}: must hold a JSON object (got {type(data).__name__})")
    return data


def _identity(path: Path) -> tuple[int, int, int]:
    """(device, inode, mtime) of a file, or zeros when it is gone."""
    try:
        st = path.stat()
    except OSError:
        return (0, 0, 0)
    return (st.st_dev, st.st_ino, st.st_mtime_ns)


class Results:
    """The results of one run, read from its directory.

    ``run.json`` is the last word on what the folder holds: its ``status`` says whether
    the run completed; the other files are read lazily, and a file read after another run
    was published into the same folder raises :class:`RecordingError` instead of mixing
    the two runs.

    Args:
        directory: a folder written by ``niswarm run`` / :func:`run_scenario`.

    Raises:
        FileNotFoundError: when the folder has no ``run.json``.
        RecordingError: (a ValueError) when ``run.json`` is not a JSON object.
    """

    def __init__(self, directory: Path | str) -> None:
        self.directory = Path(directory)
        path = self.directory / "run.json"
        if not path.is_file():
            raise FileNotFoundError(f"no run.json in {self.directory} (not a run directory)")
        self._identity = _identity(path)
        self.run: Mapping[str, Any] = _read_json(path)
        self._arrays: dict[str, NDArray[Any]] | None = None

    def _same_run(self) -> None:
        """Raise when the folder was replaced by another run since run.json was read (a run
        directory is published as a whole, so its run.json is then another file)."""
        if _identity(self.directory / "run.json") != self._identity:
            raise RecordingError(f"{self.directory} was replaced by another run while being "
                                 "read; open it again")

    @property
    def status(self) -> str:
        """The run's status, e.g. ``completed`` or ``failed: cf2.plant: ...``."""
        return str(self.run.get("status", "unknown"))

    @property
    def completed(self) -> bool:
        """Whether the run reached its end (``completed``, or ``completed with failures:
        ...`` when agents failed on the way)."""
        return self.status == "completed" or self.status.startswith("completed with failures: ")

    @cached_property
    def metrics(self) -> Mapping[str, Any] | None:
        """``metrics.json`` (None when the run recorded nothing)."""
        path = self.directory / "metrics.json"
        metrics = _read_json(path) if path.is_file() else None
        self._same_run()
        return metrics

    @cached_property
    def recording(self) -> Recording:
        """``results.npz``, validated (:func:`load_recording`).

        Raises:
            FileNotFoundError: when the run recorded nothing.
            RecordingError: when the file breaks the contract.
        """
        recording = load_recording(self.directory)
        self._same_run()
        return recording

    @cached_property
    def names(self) -> tuple[str, ...]:
        """The array names in ``results.npz`` (``t``, ``y``, ``e``, ...)."""
        return tuple(self._npz())

    def array(self, name: str) -> NDArray[Any]:
        """One array of ``results.npz`` by name (shapes in :mod:`~niswarm.orchestrator.results`).

        Raises:
            KeyError: naming the arrays that exist, when ``name`` is not one of them.
        """
        arrays = self._npz()
        if name not in arrays:
            raise KeyError(f"no array {name!r} in {self.directory / 'results.npz'} "
                           f"(has {sorted(arrays)})")
        return arrays[name]

    def _npz(self) -> dict[str, NDArray[Any]]:
        if self._arrays is None:
            path = self.directory / "results.npz"
            if not path.is_file():
                raise FileNotFoundError(f"no results.npz in {self.directory}")
            try:
                with np.load(path, allow_pickle=False) as data:
                    self._arrays = {k: data[k] for k in data.files}
            except (OSError, ValueError, zipfile.BadZipFile) as exc:
                raise RecordingError(f"{path}: not a readable results.npz ({exc})") from exc
            self._same_run()
        return self._arrays

    def __repr__(self) -> str:
        return f"Results({str(self.directory)!r}, status={self.status!r})"
